"""The stage runner: fingerprint a stage's inputs and config, skip it when done, resume it item by item.

Every stage output folder holds ``stage.json``::

    {"stage": "extract", "fingerprint": "<sha256>", "package_version": "0.1.0",
     "config": {...resolved config...}, "inputs": [{"path", "kind", "size", "mtime_ns", "files"[, "sha256"]}],
     "complete": false, "items": {"run1": {"outputs": ["frames-00000.h5"], "done_ns": 1700000000000000000}},
     "summary": null, "started_ns": ..., "finished_ns": null}

Typical use inside a stage function::

    run = StageRun(out_dir, "extract", config, [bag])
    if run.up_to_date:
        return Result(skipped=True, message=run.skip_message)   # a repeated run is a no-op and says so
    for item in items:
        if run.item_done(item):
            continue                                            # resume: finished before the interruption
        outputs = do_work(item)
        run.mark_item(item, outputs)
    run.complete({"frames": n})

The fingerprint covers the stage name, the package version, the resolved config (canonical JSON) and the identity
of every input: path (relative to the output folder), size and modification time of each file (for a folder: of
every file under it, temporaries excluded). That is cheap for multi-GB bags; pass ``hash_inputs=True`` to use
content sha256 instead (then a ``touch`` does not trigger a rerun). A changed fingerprint starts the stage
afresh: the items finished under the old fingerprint are not trusted. ``stage.json`` is rewritten atomically
under a file lock, so worker processes of one stage may mark items concurrently; the lock file is removed again
when it is released, so a finished stage leaves none.

:func:`output_lock` guards a whole output folder for one run of a stage: a second run into the same folder is
refused with "FOLDER is being written by process N (stage) since ..."; the lock of a process that died (killed,
crashed) is taken over; a clean finish removes it.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import os
import socket
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from costmap_data import __version__
from costmap_data.config import StageConfig
from costmap_data.errors import CostmapDataError, InputError
from costmap_data.io import atomic_write_json, sha256_tree

STAGE_FILE = "stage.json"
LOCK_FILE = ".stage.json.lock"
OUTPUT_LOCK = ".costmap-data.lock"
log = logging.getLogger(__name__)


class OutputBusyError(CostmapDataError):
    """Another run of a stage is writing the same output folder."""

    exit_code = 10


def record_time_ns() -> int:
    """Now, for ``stage.json``'s times, or ``SOURCE_DATE_EPOCH`` (seconds) when set: then a repeated stage gives a
    byte-identical ``stage.json`` too (its outputs are byte-identical either way)."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    return int(epoch) * 1_000_000_000 if epoch.isdigit() else time.time_ns()


def config_json(config: StageConfig | Mapping[str, Any]) -> str:
    """The resolved config as canonical JSON (sorted keys)."""
    if isinstance(config, StageConfig):
        return config.to_json()
    return json.dumps(dict(config), sort_keys=True, default=str)


def _ignored(name: str) -> bool:
    return name.endswith(".tmp") or name in (LOCK_FILE, OUTPUT_LOCK)


def input_identity(
    path: Path | str, *, hash_content: bool = False, relative_to: Path | str | None = None
) -> dict[str, Any]:
    """What identifies an input for the fingerprint: path, size, mtime (and sha256 if asked).

    ``path`` is resolved, and made relative to ``relative_to`` when given (StageRun passes its output folder, so
    moving a whole data tree, or writing into a sibling temporary folder and renaming it, keeps fingerprints).

    A folder's ``size``/``mtime_ns`` are the sum / latest of its files' (temporaries and the stage lock
    excluded) and ``files`` their count, plus ``listing``: sha256 over the relative names, sizes and mtimes.
    """
    p = Path(path)
    where = p.resolve()
    out: dict[str, Any] = {
        "path": os.path.relpath(where, Path(relative_to).resolve()) if relative_to is not None else str(where)
    }
    if p.is_file():
        st = p.stat()
        out.update(kind="file", size=st.st_size, mtime_ns=st.st_mtime_ns, files=1)
    elif p.is_dir():
        h = hashlib.sha256()
        size = mtime = count = 0
        for f in sorted(q for q in p.rglob("*") if q.is_file() and not _ignored(q.name)):
            st = f.stat()
            h.update(f"{f.relative_to(p)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
            size, mtime, count = size + st.st_size, max(mtime, st.st_mtime_ns), count + 1
        out.update(kind="dir", size=size, mtime_ns=mtime, files=count, listing=h.hexdigest())
    else:
        raise InputError("stage input not found", path=p, hint="pass an existing file or folder")
    if hash_content:
        out["sha256"] = sha256_tree(p)
        del out["mtime_ns"]
        out.pop("listing", None)
    return out


def fingerprint_of(stage: str, config: str, inputs: Sequence[Mapping[str, Any]], version: str = __version__) -> str:
    """sha256 over the stage name, package version, config JSON and input identities."""
    doc = {"stage": stage, "package_version": version, "config": json.loads(config), "inputs": list(inputs)}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


class StageRun:
    """The record of one stage output folder, ``<out_dir>/stage.json`` (see the module docstring)."""

    def __init__(
        self,
        out_dir: Path | str,
        stage: str,
        config: StageConfig | Mapping[str, Any],
        inputs: Sequence[Path | str],
        *,
        hash_inputs: bool = False,
    ) -> None:
        self.out_dir = Path(out_dir)
        self.stage = stage
        self.config_json = config_json(config)
        self.inputs = [input_identity(p, hash_content=hash_inputs, relative_to=self.out_dir) for p in inputs]
        self.fingerprint = fingerprint_of(stage, self.config_json, self.inputs)
        self.path = self.out_dir / STAGE_FILE
        self.previous: dict[str, Any] | None = self._load()

    # ------------------------------------------------------------------ state
    def _load(self) -> dict[str, Any] | None:
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return None  # an unreadable record is no record: the stage runs again and rewrites it
        return data if isinstance(data, dict) else None

    def _same(self, record: Mapping[str, Any] | None) -> bool:
        return record is not None and record.get("fingerprint") == self.fingerprint

    def _outputs_exist(self, outputs: Sequence[str]) -> bool:
        return all((self.out_dir / o).exists() for o in outputs)

    @property
    def up_to_date(self) -> bool:
        """``stage.json`` records this fingerprint, ``complete`` and outputs that still exist: skip the stage."""
        rec = self.previous
        if not self._same(rec) or rec is None or rec.get("complete") is not True:
            return False
        items = rec.get("items", {})
        return all(self._outputs_exist(v.get("outputs", [])) for v in items.values())

    @property
    def reason(self) -> str:
        """Why the stage must run (or ``"up to date"``), for the user."""
        rec = self.previous
        if rec is None:
            return f"no {STAGE_FILE} yet"
        if not self._same(rec):
            changed = []
            if rec.get("stage") != self.stage:
                changed.append("stage")
            if rec.get("package_version") != __version__:
                changed.append(f"package version ({rec.get('package_version')} -> {__version__})")
            if rec.get("config") != json.loads(self.config_json):
                changed.append("config")
            if rec.get("inputs") != self.inputs:
                changed.append("inputs")
            return "changed: " + (", ".join(changed) or "fingerprint")
        if rec.get("complete") is not True:
            done = len(rec.get("items", {}))
            return f"interrupted earlier ({done} item(s) done; resuming)"
        if not self.up_to_date:
            return "some recorded outputs are missing"
        return "up to date"

    @property
    def skip_message(self) -> str:
        """One line saying the stage is a no-op."""
        return (
            f"{self.stage}: {self.out_dir} is up to date (same inputs, config and version; "
            f"fingerprint {self.fingerprint[:12]}): nothing to do"
        )

    def item_done(self, item: str) -> bool:
        """Whether ``item`` was finished earlier under this fingerprint and its outputs still exist."""
        rec = self.previous
        if not self._same(rec) or rec is None:
            return False
        entry = rec.get("items", {}).get(item)
        return entry is not None and self._outputs_exist(entry.get("outputs", []))

    @property
    def items(self) -> dict[str, Any]:
        """Items finished under this fingerprint: name -> ``{"outputs", "done_ns"}``."""
        rec = self.previous
        return dict(rec.get("items", {})) if self._same(rec) and rec is not None else {}

    # ------------------------------------------------------------------ updates
    @contextmanager
    def _locked(self) -> Iterator[dict[str, Any]]:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        with _file_lock(self.out_dir / LOCK_FILE, blocking=True) as fd:
            assert fd is not None
            current = self._load()
            if not self._same(current) or current is None:
                current = {
                    "stage": self.stage,
                    "fingerprint": self.fingerprint,
                    "package_version": __version__,
                    "config": json.loads(self.config_json),
                    "inputs": self.inputs,
                    "complete": False,
                    "items": {},
                    "summary": None,
                    "started_ns": record_time_ns(),
                    "finished_ns": None,
                }
            yield current
            atomic_write_json(self.path, current)
            self.previous = current

    def _relative(self, p: Path | str) -> str:
        p = Path(p)
        try:
            return str(p.resolve().relative_to(self.out_dir.resolve()))
        except ValueError:
            return str(p.resolve())

    def begin(self) -> None:
        """Record that the stage started under this fingerprint (drops items of an older fingerprint)."""
        with self._locked() as rec:
            rec["complete"] = False

    def mark_item(self, item: str, outputs: Sequence[Path | str] = ()) -> None:
        """Record ``item`` as finished with its ``outputs`` (paths, stored relative to ``out_dir``)."""
        with self._locked() as rec:
            rec["items"][item] = {"outputs": [self._relative(o) for o in outputs], "done_ns": record_time_ns()}
            rec["complete"] = False

    def complete(self, summary: Mapping[str, Any] | None = None) -> None:
        """Mark the stage complete (a later run with the same fingerprint is skipped)."""
        with self._locked() as rec:
            rec["complete"] = True
            rec["summary"] = dict(summary) if summary is not None else None
            rec["finished_ns"] = record_time_ns()


# ---------------------------------------------------------------------------------------------- locks
@contextmanager
def _file_lock(path: Path, *, blocking: bool) -> Iterator[int | None]:
    """``flock`` on ``path`` (created if missing), removed again on release; yields the fd, or ``None`` when
    not ``blocking`` and another process holds it.

    The kernel drops a dead process's flock, so a lock file left by a killed process is free to take. After
    locking, the path must still name the locked file (a releaser may have unlinked it meanwhile): else retry.
    """
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            yield None
            return
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        yield fd
    finally:
        try:
            os.unlink(path)
        except FileNotFoundError:  # pragma: no cover - removed by hand
            pass
        os.close(fd)


_HELD: dict[str, int] = {}


def _holder(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8") or "{}")
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _since(ns: Any) -> str:
    try:
        return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(int(ns) / 1e9))
    except (TypeError, ValueError, OverflowError):
        return "an unknown time"


@contextmanager
def output_lock(folder: Path | str, stage: str) -> Iterator[None]:
    """Hold ``folder/.costmap-data.lock`` while a stage writes ``folder`` (re-entrant within one process).

    Raises :class:`OutputBusyError` when a live process holds it. A lock left by a dead process is taken over
    (with a warning); a clean finish or an exception removes it.
    """
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    try:
        with _output_lock(folder, stage):
            yield
    finally:
        if created and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()  # a stage refused before writing anything leaves no empty folder behind


@contextmanager
def _output_lock(folder: Path, stage: str) -> Iterator[None]:
    path = folder / OUTPUT_LOCK
    key = str(path.resolve())
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
        return
    with _file_lock(path, blocking=False) as fd:
        if fd is None:
            who = _holder(path)
            pid = who.get("pid", "?")
            raise OutputBusyError(
                f"is being written by process {pid} ({who.get('stage', 'a stage')}, on {who.get('host', '?')}) "
                f"since {_since(who.get('since_ns'))}",
                path=folder, hint="wait for it to finish; two runs writing one folder would mix their outputs",
            )
        old = _holder(path)
        if old.get("pid") not in (None, os.getpid()):
            log.warning("%s: taking over the lock of process %s (%s since %s), which is no longer running",
                        folder, old.get("pid"), old.get("stage", "?"), _since(old.get("since_ns")))
        info = {"pid": os.getpid(), "stage": stage, "host": socket.gethostname(), "since_ns": time.time_ns()}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        _HELD[key] = 1
        try:
            yield
        finally:
            del _HELD[key]
