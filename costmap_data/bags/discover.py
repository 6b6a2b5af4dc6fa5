"""Find the logs among files and folders: ROS1 bags, rosbag2 folders, bare rosbag2 storage files and MCAP files.

Rules (a folder is searched recursively, in sorted order):

- a folder holding ``metadata.yaml`` is one rosbag2 recording (its split storage files are read together);
- ``*.bag`` is a ROS1 bag;
- ``*.mcap`` is sniffed: ROS2 profile -> read as rosbag2 storage, ROS1 profile -> read with the mcap library,
  any other profile -> kept as a source that fails with "not a ROS bag" when read;
- bare rosbag2 storage files (``*.db3``, ``*.mcap``, optionally ``*.zstd`` file-compressed) without
  ``metadata.yaml``: files named ``<name>_<N>.<ext>`` in one folder are the splits of one recording;
- anything else (licences, ``-wal``/``-shm`` SQLite side files, ``*.bag.active``) is ignored inside folders.

Every source gets a run id: the bag's stem or the folder's name, made unique by prefixing parent folder names
(``mcap-wbag`` and ``sqlite3-wbag``), restricted to ``[A-Za-z0-9._-]``. The same inputs always give the same ids.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from costmap_data.errors import InputError

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
_SPLIT_RE = re.compile(r"^(?P<base>.+)_(?P<index>\d+)\.(?P<ext>db3|mcap)(?P<zstd>\.zstd)?$")
_STORAGE_RE = re.compile(r"^.+\.(db3|mcap)(\.zstd)?$")
_RUN_CHARS = re.compile(r"[^A-Za-z0-9._-]+")


class BagKind(str, Enum):
    """How a source is read."""

    ros1 = "ros1"                  # ROS1 .bag file(s), rosbags rosbag1 reader
    rosbag2 = "rosbag2"            # rosbag2 folder with metadata.yaml
    rosbag2_files = "rosbag2_files"  # bare rosbag2 storage file(s) (.db3 / ROS2-profile .mcap, maybe .zstd)
    mcap_ros1 = "mcap_ros1"        # MCAP with the ROS1 profile, read with the mcap library
    not_ros = "not_ros"            # an MCAP (or other file) that is not a ROS log: fails with a clear reason


@dataclass(frozen=True)
class BagSource:
    """One recording: what to read and the run id its output goes to.

    ``root`` is the file or folder the user's input resolved to (a rosbag2 folder, a bag file, or for split
    bare storage files the first file); ``paths`` are the files (or the folder) handed to the reader.
    """

    run_id: str
    kind: BagKind
    root: Path
    paths: tuple[Path, ...]
    note: str = ""

    @property
    def label(self) -> str:
        """How messages name this source: the path a user typed or found."""
        return str(self.root)


def mcap_profile(path: Path) -> str | None:
    """The profile string of an MCAP file's Header record, or ``None`` when it is not an MCAP file."""
    with open(path, "rb") as fh:
        head = fh.read(8 + 1 + 8 + 4)
        if len(head) < 21 or not head.startswith(MCAP_MAGIC) or head[8] != 0x01:
            return None
        size = int.from_bytes(head[17:21], "little")
        if size > 1 << 16:
            return None
        return fh.read(size).decode("utf-8", "replace")


def sniff(path: Path) -> BagKind | None:
    """Kind of a single file from its name and first bytes; ``None`` for files that are not logs."""
    name = path.name
    if name.endswith(".bag"):
        return BagKind.ros1
    if name.endswith(".mcap"):
        profile = mcap_profile(path)
        if profile == "ros2":
            return BagKind.rosbag2_files
        if profile == "ros1":
            return BagKind.mcap_ros1
        return BagKind.not_ros
    if _STORAGE_RE.match(name):
        return BagKind.rosbag2_files
    return None


def _walk(folder: Path) -> Iterable[tuple[Path, list[Path]]]:
    """(folder, its files) for every folder below ``folder`` that is not inside a rosbag2 recording."""
    stack = [folder]
    while stack:
        current = stack.pop()
        if (current / "metadata.yaml").is_file():
            yield current, []
            continue
        try:
            entries = sorted(current.iterdir())
        except OSError as err:
            raise InputError(f"cannot list folder: {err}", path=current) from err
        yield current, [p for p in entries if p.is_file()]
        stack.extend(reversed([p for p in entries if p.is_dir() and not p.name.startswith(".")]))


def _group_bare(files: list[Path]) -> list[tuple[Path, ...]]:
    """Group bare storage files of one folder into recordings (``name_0.db3``, ``name_1.db3`` -> one)."""
    groups: dict[tuple[str, str], list[tuple[int, Path]]] = defaultdict(list)
    singles: list[tuple[Path, ...]] = []
    for f in files:
        m = _SPLIT_RE.match(f.name)
        if m:
            groups[(m.group("base"), m.group("ext"))].append((int(m.group("index")), f))
        else:
            singles.append((f,))
    out = [tuple(p for _, p in sorted(members)) for members in groups.values()]
    return sorted(out + singles)


def _sources_in(folder: Path, files: list[Path]) -> list[tuple[BagKind, Path, tuple[Path, ...]]]:
    if (folder / "metadata.yaml").is_file():
        return [(BagKind.rosbag2, folder, (folder,))]
    found: list[tuple[BagKind, Path, tuple[Path, ...]]] = []
    bare: list[Path] = []
    for f in files:
        kind = sniff(f)
        if kind is None:
            continue
        if kind is BagKind.rosbag2_files:
            bare.append(f)
        else:
            found.append((kind, f, (f,)))
    for group in _group_bare(bare):
        found.append((BagKind.rosbag2_files, group[0], group))
    return found


def _base_name(kind: BagKind, root: Path, paths: tuple[Path, ...]) -> str:
    if kind is BagKind.rosbag2:
        return root.name
    name = root.name
    if len(paths) > 1 and (m := _SPLIT_RE.match(name)):
        return m.group("base")
    for suffix in (".zstd", ".db3", ".mcap", ".bag"):
        name = name.removesuffix(suffix)
    return name


def assign_run_ids(items: Sequence[tuple[BagKind, Path, tuple[Path, ...]]]) -> list[str]:
    """Unique, readable run ids: the base name; where names clash, prefixed by the nearest parent folder names
    that tell the clashing logs apart (``a/bags/x.bag``, ``b/bags/x.bag`` -> ``a-x``, ``b-x``)."""
    bases = [_RUN_CHARS.sub("_", _base_name(k, r, p)) or "run" for k, r, p in items]
    parents = [[q for q in r.resolve().parent.parts[::-1] if q not in ("/", "")] for _, r, _ in items]
    groups: dict[str, list[int]] = defaultdict(list)
    for n, base in enumerate(bases):
        groups[base].append(n)
    ids = list(bases)
    for members in groups.values():
        if len(members) < 2:
            continue
        depth = max(len(parents[n]) for n in members)
        levels: list[int] = []
        for level in range(depth):
            names = {parents[n][level] if level < len(parents[n]) else "" for n in members}
            if len(names) > 1:  # this ancestor level differs: it helps tell them apart
                levels.append(level)
                labels = {tuple(parents[n][lv] if lv < len(parents[n]) else "" for lv in levels) for n in members}
                if len(labels) == len(members):
                    break
        for n in members:
            prefix = [_RUN_CHARS.sub("_", parents[n][lv]) for lv in reversed(levels) if lv < len(parents[n])]
            ids[n] = "-".join([*prefix, bases[n]])
    clash = {i for i in ids if ids.count(i) > 1}  # same folders all the way up (a.bag beside a.mcap)
    return [f"{i}-{_RUN_CHARS.sub('_', items[n][1].name.split('.', 1)[-1]) or items[n][0].value}"
            if i in clash else i for n, i in enumerate(ids)]


def discover(inputs: Sequence[Path]) -> list[BagSource]:
    """All recordings found in ``inputs`` (files and folders, mixed), sorted by run id.

    Raises :class:`InputError` for an input that does not exist or a folder with no log in it. Files that
    are named explicitly but are not logs become :attr:`BagKind.not_ros` sources (they fail when read).
    """
    items: list[tuple[BagKind, Path, tuple[Path, ...]]] = []
    for raw in inputs:
        path = Path(raw)
        if not path.exists():
            raise InputError("input does not exist", path=path, hint="pass bag files or folders that hold them")
        if path.is_dir():
            found = [s for folder, files in _walk(path) for s in _sources_in(folder, files)]
            if not found:
                raise InputError(
                    "no ROS1 bag, rosbag2 folder or MCAP file found in this folder (searched recursively)",
                    path=path,
                )
            items.extend(found)
        elif (path.parent / "metadata.yaml").is_file() and _STORAGE_RE.match(path.name):
            items.append((BagKind.rosbag2, path.parent, (path.parent,)))  # a storage file of a recording
        else:
            kind = sniff(path) or BagKind.not_ros
            items.append((kind, path, (path,)))
    unique: dict[tuple[Path, ...], tuple[BagKind, Path, tuple[Path, ...]]] = {}
    for item in items:
        unique.setdefault(tuple(p.resolve() for p in item[2]), item)
    deduped = list(unique.values())
    ids = assign_run_ids(deduped)
    sources = [
        BagSource(run_id=i, kind=k, root=r, paths=p, note=_note(k, p))
        for i, (k, r, p) in zip(ids, deduped, strict=True)
    ]
    return sorted(sources, key=lambda s: s.run_id)


def _note(kind: BagKind, paths: tuple[Path, ...]) -> str:
    if kind is BagKind.rosbag2_files:
        return (
            "no metadata.yaml: the storage files are read directly (run `ros2 bag reindex` on the folder to "
            "restore the metadata)"
        )
    return ""
