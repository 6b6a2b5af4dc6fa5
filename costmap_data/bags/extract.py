"""The ``extract`` stage: logs -> ``DATA/raw/<run>/`` (frames-*.h5, series.h5, extract_report.json, stage.json).

One run per log (see :mod:`costmap_data.bags.discover` for run ids). Each run is written into a temporary
folder ``DATA/raw/.<run>.<random>.tmp`` and renamed into place only when complete, so a failed or killed run
leaves nothing that looks like output; a run whose inputs and config are unchanged is skipped (``stage.json``).
Runs go to a process pool (``workers``); each run's output depends only on its log and the config, never on the
worker count. A log that cannot be read fails its run with a one-line reason; the other runs are still written.

``extract_report.json``::

    {"source": PATH, "topics": {TOPIC: {"type": T, "messages": N, "extracted": M, "dropped": K,
     "reasons": {REASON: COUNT}}}, "time_range_ns": [first, last] | null, "warnings": [...][, "damaged": [...]]}

``messages`` is what the log's index/metadata says the topic holds (independent of extraction);
``messages == extracted + dropped`` always: a topic without a role is dropped as ``unused_topic``, messages the
metadata promises but the reader does not yield are ``not_yielded`` (and a warning); messages in a damaged ROS1
chunk are ``damaged_chunk``, and ``"damaged"`` lists each damaged chunk (file, byte range, time range, messages
per topic, error), also as a warning.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from costmap_data.bags.config import ExtractConfig, ImageCheck
from costmap_data.bags.detect import RoleChoice, choose_roles, extra_cameras
from costmap_data.bags.discover import BagKind, BagSource, discover
from costmap_data.bags.imuqueue import IMU_TYPE, ImuQueue
from costmap_data.errors import CostmapDataError

REPORT = "extract_report.json"
STAGE = "extract"
SERIES_ROLES = ("imu", "gps", "odom", "chassis", "camera_info")

ProgressFn = Callable[[str, int, int], None]
"""``progress(run_id, done, total)``: messages of the role topics read so far, of ``total``."""


@dataclass
class RunResult:
    """Outcome of one run: ``status`` is "done", "skipped" (up to date) or "failed" (``error`` says why)."""

    run_id: str
    source: str
    status: str
    error: str = ""
    frames: int = 0
    series: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    out_dir: str = ""


@dataclass
class ExtractResult:
    """Outcome of the stage: one :class:`RunResult` per discovered log, sorted by run id."""

    runs: list[RunResult]

    @property
    def failed(self) -> dict[str, str]:
        """run id -> reason, for the runs that failed."""
        return {r.run_id: r.error for r in self.runs if r.status == "failed"}


def _decode_errors() -> tuple[type[BaseException], ...]:
    import struct

    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (SerdeError, TypesysError, struct.error, ValueError, IndexError, KeyError, TypeError,
            AttributeError, UnicodeDecodeError)


def extract_bag(source: BagSource, raw_dir: Path, config: ExtractConfig,
                progress: ProgressFn | None = None) -> RunResult:
    """Extract one log into ``raw_dir/<run_id>``; failures of the log are returned, not raised."""
    from costmap_data.stage import StageRun

    final = raw_dir / source.run_id
    inputs = list(source.paths)
    try:
        if StageRun(final, STAGE, config, inputs).up_to_date:
            return RunResult(source.run_id, source.label, "skipped", out_dir=str(final))
    except CostmapDataError as err:  # e.g. the log vanished since discovery
        return RunResult(source.run_id, source.label, "failed", error=err.message)
    for old in raw_dir.glob(f".{source.run_id}.*.tmp"):
        shutil.rmtree(old, ignore_errors=True)  # left by a killed earlier run of this log
    tmp = Path(tempfile.mkdtemp(prefix=f".{source.run_id}.", suffix=".tmp", dir=raw_dir))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)
    try:
        result = _extract_into(source, tmp, config, progress)
        run = StageRun(tmp, STAGE, config, inputs)
        outputs = sorted(p for p in tmp.iterdir() if not p.name.startswith("."))
        run.mark_item(source.run_id, outputs)
        run.complete({"frames": result.frames, "series": result.series})
        _swap(tmp, final)
    except CostmapDataError as err:
        return RunResult(source.run_id, source.label, "failed", error=err.message)
    except Exception as err:  # noqa: BLE001 - anything else that goes wrong with one log fails that log only
        return RunResult(source.run_id, source.label, "failed", error=unexpected_failure(source.label, err))
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    result.out_dir = str(final)
    return result


def unexpected_failure(label: str, err: BaseException) -> str:
    """One line for an error that is not one of the project's own (a library or internal failure)."""
    text = " ".join(str(a) for a in err.args).strip().replace("\n", " ")
    return (f"{label}: unexpected {type(err).__name__}{': ' + text if text else ''} "
            "(the log may be damaged; if it is not, please report this)")


def _swap(tmp: Path, final: Path) -> None:
    """Put the finished folder ``tmp`` at ``final`` (an older output is moved aside, then removed)."""
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old-{os.getpid()}.tmp")
        final.rename(old)
    tmp.rename(final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@dataclass
class _Tally:
    """What reading a log's role topics counted, per topic."""

    read: Counter[str] = field(default_factory=Counter)
    lost: Counter[str] = field(default_factory=Counter)  # in damaged chunks (the reader's ``damage``)
    unused: Counter[str] | None = None  # messages of the topics without a role, when counted (rosbag2)
    undecodable: Counter[str] = field(default_factory=Counter)
    first_error: dict[str, str] = field(default_factory=dict)
    outside: Counter[str] = field(default_factory=Counter)  # outside the --start/--end window


@dataclass
class _Summary:
    """The report's topics, the series groups to write and the warnings, built after reading."""

    topics: dict[str, dict[str, Any]] = field(default_factory=dict)
    groups: dict[str, dict[str, Any]] = field(default_factory=dict)
    group_attrs: dict[str, dict[str, Any]] = field(default_factory=dict)
    stamps: list[int] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _extract_into(source: BagSource, out: Path, config: ExtractConfig, progress: ProgressFn | None) -> RunResult:
    """Read ``source`` and write frames-*.h5, series.h5 and the report into ``out`` (a fresh folder)."""
    from costmap_data.bags.reader import map_file, open_bag
    from costmap_data.bags.series import Collector
    from costmap_data.io import atomic_write_json
    from costmap_data.shards.layout import RAW_SERIES, SERIES
    from costmap_data.shards.writer import write_file

    # The inputs' digests (recorded in every shard) are computed in a thread while the log is read; frames are
    # buffered (up to FrameSink.max_buffer_bytes) until they are known, because the frame writer records them.
    # A ROS1 bag is memory-mapped once, for its digest and for the reader.
    maps = {str(p): m for p in source.paths if source.kind is BagKind.ros1 and (m := map_file(p)) is not None}
    hasher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hash-inputs")
    hashing = hasher.submit(_input_records, source.paths, maps)
    hasher.shutdown(wait=False)
    with open_bag(source, config.typestore, maps) as reader:
        roles = choose_roles(reader.topics, config.topics, label=source.label, include=config.include_topics,
                             exclude=config.exclude_topics)
        sink = _frame_sink(roles["camera"], out, config, hashing)
        sinks = {sink.topic: sink} if sink is not None else {}
        for topic, folder in extra_cameras(reader.topics, config, roles["camera"].topic, source.label).items():
            (out / folder).mkdir(parents=True)
            sinks[topic] = _frame_sink(RoleChoice("camera", topic, reader.topics[topic].msgtype, "override"),
                                       out / folder, config, hashing)
        collectors = {
            c.topic: Collector(role, c.topic, c.msgtype, config.use_log_time, reader.topics[c.topic].count)
            for role in SERIES_ROLES if (c := roles[role]).topic is not None and c.msgtype is not None
        }
        try:
            tally = _read(reader, source.run_id, sinks, collectors, progress, config)
            _count_unused(reader, sinks, collectors, tally)
            for damaged in reader.damage:
                tally.lost.update(damaged.messages)
            for each in sinks.values():
                each.close()
        except BaseException:
            for each in sinks.values():
                each.abort()
            raise
    summary = _summarise(reader.topics, roles, sinks, collectors, tally)
    warnings = [*reader.warnings, *(d.describe() for d in reader.damage), *summary.warnings]
    write_file(out / SERIES, RAW_SERIES, config=config, inputs=hashing.result(), groups=summary.groups,
               group_attrs=summary.group_attrs, attrs={"source": source.label, "run": source.run_id})
    stamps = summary.stamps
    report: dict[str, Any] = {
        "source": source.label,
        "topics": summary.topics,
        "time_range_ns": [min(stamps), max(stamps)] if stamps else None,
        "warnings": warnings,
    }
    if len(sinks) > 1:
        report["cameras"] = {t: (Path(k.folder).relative_to(out).as_posix() if Path(k.folder) != out else ".")
                             for t, k in sinks.items()}
    if reader.damage:
        report["damaged"] = [d.to_dict() for d in reader.damage]
    atomic_write_json(out / REPORT, report)
    return RunResult(source.run_id, source.label, "done", frames=sink.kept if sink else 0,
                     series={g: int(a["stamp_ns"].size) for g, a in summary.groups.items()}, warnings=warnings)


def _input_records(paths: Sequence[Path], maps: dict[str, memoryview]) -> list[Any]:
    """The :class:`~costmap_data.shards.meta.InputRecord` of each input; a file in ``maps`` is hashed from its
    mapping (the same BLAKE3 digest of its bytes as ``InputRecord.of``, whose mapping it saves)."""
    from costmap_data.shards import digest as dg
    from costmap_data.shards.meta import InputRecord

    out = []
    for p in paths:
        view = maps.get(str(p))
        if view is None or dg.default_algorithm() != dg.BLAKE3:
            out.append(InputRecord.of(p))
            continue
        h = dg.new_hash(dg.BLAKE3)
        h.update(view)
        out.append(InputRecord(Path(p).absolute().as_posix(), str(h.hexdigest()), view.nbytes, dg.BLAKE3))
    return out


def _frame_sink(cam: Any, out: Path, config: ExtractConfig, hashing: Future[Any]) -> Any:
    """The camera topic's :class:`~costmap_data.bags.frames.FrameSink`, or ``None`` without a camera."""
    from costmap_data.bags.frames import COMPRESSED, FrameSink
    from costmap_data.shards.layout import FRAMES, RAW_FRAMES
    from costmap_data.shards.writer import ShardSetWriter

    if cam.topic is None or cam.msgtype is None:
        return None

    def make_writer(folder: Path, attrs: dict[str, Any]) -> ShardSetWriter:
        return ShardSetWriter(folder, FRAMES, RAW_FRAMES, config=config, inputs=hashing.result(),
                              max_shard_bytes=config.max_shard_bytes, attrs=attrs)

    decode = config.image_check is not ImageCheck.header
    full = config.image_check is ImageCheck.full
    heavy = decode or cam.msgtype != COMPRESSED  # decoding JPEGs or encoding PNGs: use threads
    return FrameSink(out, cam.topic, cam.msgtype, config.use_log_time, decode, make_writer,
                     threads=min(4, os.cpu_count() or 1) if heavy else 1, ready=hashing.done, full=full)


def _read(reader: Any, run_id: str, sinks: dict[str, Any], collectors: dict[str, Any], progress: ProgressFn | None,
          config: ExtractConfig | None = None) -> _Tally:
    """Feed every message of the role topics to the frame sink or its series collector.

    CompressedImage, Imu, Odometry and CameraInfo messages of the standard layout are read straight from their
    bytes (no generic deserialisation; :mod:`costmap_data.bags.fastparse`); anything else, or a layout that does
    not add up, goes through rosbags' decoder.
    """
    from costmap_data.bags.frames import COMPRESSED, parse_compressed

    decode_errors = _decode_errors()
    tally = _Tally()
    imus = ImuQueue(reader, collectors, tally, decode_errors)
    wanted = set(collectors) | set(sinks)
    total = sum(reader.topics[t].count for t in wanted)
    done = 0
    window: tuple[int, int] | None = None
    windowed = config is not None and (config.start is not None or config.end is not None)
    is_ros1, read = reader.is_ros1, tally.read
    for msg in reader.messages(wanted) if wanted else ():
        read[msg.topic] += 1
        done += 1
        if progress is not None and done % 256 == 0:
            progress(run_id, done, total)
        if windowed and config is not None:
            window = window or config.window_ns(msg.log_time_ns)  # relative bounds count from the first message
            if window is not None and not window[0] <= msg.log_time_ns <= window[1]:
                tally.outside[msg.topic] += 1
                continue
        sink = sinks.get(msg.topic)
        to_sink = sink is not None
        if sink is not None and sink.msgtype == COMPRESSED:
            try:
                view = parse_compressed(msg.data, is_ros1)
            except ValueError:  # not the standard layout: decoded below
                pass
            else:
                sink.add(view, msg.log_time_ns)
                continue
        elif not to_sink and msg.msgtype == IMU_TYPE:
            imus.add(msg)
            continue
        elif not to_sink and msg.topic in imus.pending:  # this topic's IMU messages go first (arrival order)
            imus.flush(msg.topic)
        if not to_sink and (fast := _fast_row(msg.msgtype, collectors[msg.topic].role)) is not None:
            parsed = _try(fast, msg.data, is_ros1)
            if parsed is not None:
                collectors[msg.topic].add_row(parsed[3], parsed[0], parsed[1], parsed[2], msg.log_time_ns)
                continue
        try:
            decoded = reader.deserialize(msg.data, msg.msgtype)
            if not to_sink:
                collectors[msg.topic].add(decoded, msg.log_time_ns)
        except decode_errors as err:
            tally.undecodable[msg.topic] += 1
            tally.first_error.setdefault(msg.topic, f"{type(err).__name__}: {err}")
            continue
        if sink is not None:
            sink.add(decoded, msg.log_time_ns)
    imus.flush()
    if progress is not None:
        progress(run_id, done, max(total, done))
    return tally


def _count_unused(reader: Any, sinks: dict[str, Any], collectors: dict[str, Any], tally: _Tally) -> None:
    """rosbag2 only: count the messages of the topics without a role (metadata.yaml may promise more than the
    storage holds; a ROS1 bag's counts come from its own index)."""
    unused = [t for t, m in reader.topics.items() if m.count and t not in sinks and t not in collectors]
    if reader.is_ros1 or not unused:
        return
    tally.unused = Counter(msg.topic for msg in reader.messages(unused))


def _unused_entry(entry: dict[str, Any], topic: str, count: int, counted: Counter[str] | None,
                  warnings: list[str]) -> None:
    """Report entry of a topic without a role: ``unused_topic``, and ``not_yielded`` for what the reader lacks."""
    if not count:
        return
    read = count if counted is None else counted[topic]
    reasons = {"unused_topic": read} if read else {}
    if read < count:
        reasons["not_yielded"] = count - read
        warnings.append(f"{topic}: the log's metadata promises {count} messages but the reader yielded {read}")
    entry["messages"] = entry["dropped"] = max(count, read)
    entry["reasons"] = reasons


def _fast_row(msgtype: str, role: str) -> Callable[..., Any] | None:
    """The bytes parser making ``role``'s rows from ``msgtype`` messages, if there is one."""
    from costmap_data.bags.fastparse import FAST_ROWS

    fast = FAST_ROWS.get(msgtype)
    return fast[1] if fast is not None and fast[0] == role else None


def _try(parse: Callable[..., Any], *args: Any) -> Any:
    """``parse(*args)``, or ``None`` when the bytes do not have the standard layout (the caller decodes)."""
    try:
        return parse(*args)
    except ValueError:
        return None


def _summarise(topics: dict[str, Any], roles: dict[str, Any], sinks: dict[str, Any], collectors: dict[str, Any],
               tally: _Tally) -> _Summary:
    """Report entries for every topic (``messages == extracted + dropped``), series groups and warnings."""
    out = _Summary()
    for topic, meta in topics.items():
        entry: dict[str, Any] = {"type": meta.msgtype, "messages": meta.count, "extracted": 0, "dropped": 0,
                                 "reasons": {}}
        out.topics[topic] = entry
        sink = sinks.get(topic)
        is_camera = sink is not None
        if not is_camera and topic not in collectors:
            _unused_entry(entry, topic, meta.count, tally.unused, out.warnings)
            continue
        reasons: Counter[str] = Counter()
        if tally.undecodable[topic]:
            reasons["undecodable"] = tally.undecodable[topic]
            out.warnings.append(
                f"{topic}: {tally.undecodable[topic]} message(s) could not be decoded "
                f"({tally.first_error[topic]}); pass --typestore matching the log's ROS distribution"
            )
        if sink is not None:
            reasons.update(sink.dropped)
            entry["extracted"] = sink.kept
            out.stamps.extend([min(sink.stamps), max(sink.stamps)] if sink.stamps else [])
            if sink.chooser.warning:
                out.warnings.append(sink.chooser.warning)
            for why, detail in sink.first_error.items():
                out.warnings.append(f"{topic}: {sink.dropped[why]} frame(s) dropped as {why} (first: {detail})")
            out.warnings.extend(sink.notes)
            _dropped_warnings(out.warnings, topic, sink.dropped, skip={*sink.first_error, "duplicate_stamp"})
            _order_warnings(out.warnings, topic, sink.out_of_order, sink.duplicates)
        else:
            col = collectors[topic]
            arrays, attrs, order = col.finish()
            reasons.update(col.dropped)
            _dropped_warnings(out.warnings, topic, col.dropped, skip={"duplicate_stamp"})
            if order.duplicates:
                reasons["duplicate_stamp"] += order.duplicates
            entry["extracted"] = int(order.keep.size)
            if col.chooser.warning:
                out.warnings.append(col.chooser.warning)
            _order_warnings(out.warnings, topic, order.out_of_order, order.duplicates)
            if order.keep.size:
                out.groups[col.role], out.group_attrs[col.role] = arrays, attrs
                out.stamps.extend([int(arrays["stamp_ns"][0]), int(arrays["stamp_ns"][-1])])
        read, lost = tally.read[topic], tally.lost[topic]
        if tally.outside[topic]:
            reasons["outside_window"] = tally.outside[topic]
        if lost:
            reasons["damaged_chunk"] = lost
        if meta.count > read + lost:
            reasons["not_yielded"] = meta.count - read - lost
            out.warnings.append(
                f"{topic}: the log's metadata promises {meta.count} messages but the reader yielded {read + lost} "
                "(e.g. a QoS or type mismatch between metadata and storage)"
            )
        elif meta.count < read + lost:
            out.warnings.append(f"{topic}: the reader yielded {read} messages, the metadata says {meta.count}")
            entry["messages"] = read
        entry["reasons"] = dict(sorted(reasons.items()))
        entry["dropped"] = entry["messages"] - entry["extracted"]
    if missing := [r for r, c in roles.items() if c.topic is None]:
        flags = ", ".join(f"--{r.replace('_', '-')}-topic" for r in missing)
        out.warnings.append(f"no topic of the expected type for: {', '.join(missing)} "
                            f"(pass {flags} if the log has one under another type)")
    if not any(m.count for m in topics.values()):
        out.warnings.append("the log holds no messages")
    return out


def _dropped_warnings(warnings: list[str], topic: str, dropped: Counter[str], skip: set[str]) -> None:
    """A warning for every drop reason not already explained by another warning (nothing is dropped silently)."""
    for why, n in sorted(dropped.items()):
        if n and why not in skip:
            warnings.append(f"{topic}: {n} message(s) dropped as {why}")


def _order_warnings(warnings: list[str], topic: str, out_of_order: int, duplicates: int) -> None:
    if out_of_order:
        warnings.append(f"{topic}: {out_of_order} message(s) out of stamp order: sorted by stamp")
    if duplicates:
        warnings.append(f"{topic}: {duplicates} duplicate stamp(s): dropped (the first logged is kept)")


# ---------------------------------------------------------------------------------------------- the stage
def _worker(source: BagSource, raw_dir: Path, config_json: str, queue: Any) -> RunResult:
    config = ExtractConfig.model_validate_json(config_json)

    def progress(run_id: str, done: int, total: int) -> None:
        queue.put((run_id, done, total))

    return extract_bag(source, raw_dir, config, progress if queue is not None else None)


def extract(inputs: Sequence[Path], out: Path, config: ExtractConfig, *, workers: int = 1,
            progress: ProgressFn | None = None, sources: Sequence[BagSource] | None = None,
            executor: Any = None) -> ExtractResult:
    """Extract every log found in ``inputs`` into ``out/raw/<run>/``; returns one result per log.

    ``executor`` (:mod:`costmap_data.executor`, e.g. Ray) runs one task per log instead of the local pool;
    progress is then reported per finished log.

    Raises :class:`~costmap_data.errors.InputError` when an input does not exist (before any work); logs that
    fail are reported in the result (``ExtractResult.failed``), the others are written.
    """
    from costmap_data.stage import output_lock

    sources = list(sources) if sources is not None else discover(inputs)
    raw_dir = Path(out) / "raw"
    with output_lock(raw_dir, STAGE):  # a second extract into the same folder is refused
        if executor is not None:
            return _extract_on(executor, sources, raw_dir, config, progress)
        if workers <= 1 or len(sources) <= 1:
            return ExtractResult([extract_bag(s, raw_dir, config, progress) for s in sources])
        return _extract_pool(sources, raw_dir, config, workers, progress)


def _extract_pool(sources: list[BagSource], raw_dir: Path, config: ExtractConfig, workers: int,
                  progress: ProgressFn | None) -> ExtractResult:
    import multiprocessing

    with multiprocessing.Manager() as manager:
        queue = manager.Queue() if progress is not None else None
        stop = threading.Event()
        pump = threading.Thread(target=_pump, args=(queue, progress, stop), daemon=True) if queue else None
        if pump is not None:
            pump.start()
        try:
            with ProcessPoolExecutor(max_workers=min(workers, len(sources))) as pool:
                futures = [pool.submit(_worker, s, raw_dir, config.to_json(), queue) for s in sources]
                results = [_result(f, s) for f, s in zip(futures, sources, strict=True)]
        finally:
            stop.set()
            if pump is not None:
                pump.join()
    return ExtractResult(results)


def _task(args: tuple[BagSource, Path, str]) -> RunResult:
    """One log as an executor task (module level: it runs in another process or on another machine)."""
    return _worker(args[0], args[1], args[2], None)


def _extract_on(executor: Any, sources: list[BagSource], raw_dir: Path, config: ExtractConfig,
                progress: ProgressFn | None) -> ExtractResult:
    results: dict[int, RunResult] = {}
    for i, outcome in executor.run(_task, [(s, raw_dir, config.to_json()) for s in sources]):
        s = sources[i]
        if isinstance(outcome, BaseException):  # e.g. a node lost more often than the retries allow
            outcome = RunResult(s.run_id, s.label, "failed", error=unexpected_failure(s.label, outcome))
        results[i] = outcome
        if progress is not None:
            progress(s.run_id, 1, 1)
    return ExtractResult([results[i] for i in range(len(sources))])


def _result(future: Future[RunResult], source: BagSource) -> RunResult:
    """A worker's result; a worker that died (killed, out of memory, crashed) fails its log only."""
    try:
        return future.result()
    except Exception as err:  # noqa: BLE001 - e.g. BrokenProcessPool
        return RunResult(source.run_id, source.label, "failed", error=unexpected_failure(source.label, err))


def _pump(queue: Any, progress: ProgressFn, stop: threading.Event) -> None:
    """Forward progress events from the worker processes to ``progress`` (in the calling process)."""
    import queue as queue_mod

    while True:
        try:
            run_id, done, total = queue.get(timeout=0.1)
        except queue_mod.Empty:
            if stop.is_set():
                return
            continue
        progress(run_id, done, total)
