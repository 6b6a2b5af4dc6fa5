"""The ROS1 chunk reader's fast record path (memory-mapped chunks, message bytes as views, the usual record
headers in one unpack) yields exactly what rosbags' own record reader yields, on clean and damaged bags, with
the same damage records; the fast path is taken for rosbags-, rospy- and C++-rosbag-written records."""

from __future__ import annotations

import mmap
from pathlib import Path
from typing import Any

import pytest

from costmap_data.bags import ros1chunks
from costmap_data.bags.reader import make_typestore
from tests.bags.bagfixtures import messages, write_ros1

REAL = Path(__file__).resolve().parents[3] / "shared" / "real" / "bags"


def _read(path: Path, fast: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], list[dict[str, Any]]]:
    from rosbags.rosbag1 import Reader

    with monkeypatch.context() as m:
        if not fast:
            m.setattr(ros1chunks, "_fast_record", lambda chunk, offset, hint: None)
        damage: list[ros1chunks.Damage] = []
        with Reader(path) as reader, open(path, "rb") as fh:
            mapped = memoryview(mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)) if fast else None
            got = [(c.id, t, bytes(d)) for c, t, d in ros1chunks.iterate_ros1(reader, reader.connections, damage,
                                                                                 mapped)]
    return got, [d.to_dict() for d in damage]


def _bag(tmp_path: Path, compression: str | None = None) -> Path:
    from rosbags.rosbag1 import Writer

    store = make_typestore("ros1_noetic")
    msgs, _ = messages(store, n_frames=12)
    path = tmp_path / f"clean-{compression}.bag"
    if compression is None:
        write_ros1(path, msgs, store)
        return path
    w = Writer(path)
    w.set_compression(Writer.CompressionFormat[compression.upper()])
    with w:
        conns: dict[str, Any] = {}
        for topic, t, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=store)
            w.write(conns[topic], t, store.serialize_ros1(msg, msg.__msgtype__))
    return path


def _real_bags() -> list[Path]:
    return sorted(p for p in REAL.rglob("*.bag") if p.stat().st_size > 0) if REAL.is_dir() else []


@pytest.mark.parametrize("compression", [None, "lz4", "bz2"])
def test_fast_path_equals_rosbags_on_clean_bags(tmp_path: Path, compression: str | None,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    path = _bag(tmp_path, compression)
    fast, slow = _read(path, True, monkeypatch), _read(path, False, monkeypatch)
    assert fast == slow
    assert fast[0] and not fast[1]


def test_fast_path_equals_rosbags_on_real_bags(monkeypatch: pytest.MonkeyPatch) -> None:
    from rosbags.rosbag1 import Reader

    bags = _real_bags()
    if not bags:
        pytest.skip(f"no real ROS1 bags under {REAL}")
    compared = 0
    for path in bags:
        try:
            with Reader(path):
                pass
        except Exception:  # noqa: BLE001 - a bag rosbags cannot open is another test's business (salvage)
            continue
        assert _read(path, True, monkeypatch) == _read(path, False, monkeypatch), path
        compared += 1
    assert compared >= 3


def test_every_usual_record_layout_takes_the_one_unpack(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """rosbags/rospy (op, conn, time) and C++ rosbag (conn, op, time, sorted) headers: no general parse."""
    paths = [_bag(tmp_path), *(p for p in _real_bags() if p.name in ("example.bag", "example-lz4.bag"))]
    general: list[int] = []
    real_general = ros1chunks._general_record
    monkeypatch.setattr(ros1chunks, "_general_record", lambda c, o: general.append(o) or real_general(c, o))
    for path in paths:
        got, damage = _read(path, True, monkeypatch)
        assert got and not damage
    assert general == []


def _damage(path: Path, find: bytes, replace: bytes, nth: int = 3) -> Path:
    """A copy of ``path`` with the ``nth`` occurrence of ``find`` replaced (same length)."""
    raw = bytearray(path.read_bytes())
    at = -1
    for _ in range(nth):
        at = raw.index(find, at + 1)
    raw[at:at + len(find)] = replace
    out = path.with_name(f"damaged-{find.hex()}-{replace.hex()}.bag")
    out.write_bytes(bytes(raw))
    return out


@pytest.mark.parametrize("find,replace", [
    (b"\x04\x00\x00\x00op=\x02", b"\x04\x00\x00\x00oq=\x02"),   # op missing: rosbags' KeyError path
    (b"\x04\x00\x00\x00op=\x02", b"\x04\x00\x00\x00op=\x04"),   # not a message data record
    (b"op=\x02\x09\x00\x00\x00conn=", b"op=\x02\x09\x00\x00\x00conn\xff"),  # a field without '='
    (b"\x0d\x00\x00\x00time=", b"\x0d\x00\x00\x00tim\xe9="),    # a name that is not ASCII
    (b"\x0d\x00\x00\x00time=", b"\xff\x00\x00\x00time="),       # a field size past the header
    (b"&\x00\x00\x00\x04\x00\x00\x00op=", b"\xff\xff\x00\x00\x04\x00\x00\x00op="),  # header length past the chunk
])
def test_damaged_records_are_the_same_damage(tmp_path: Path, find: bytes, replace: bytes,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    path = _damage(_bag(tmp_path), find, replace)
    fast, slow = _read(path, True, monkeypatch), _read(path, False, monkeypatch)
    assert fast == slow
    assert fast[1], "the damage must be found"
