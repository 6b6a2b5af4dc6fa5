"""Check the recorded content digests of the shards a run is about to read, once, before it reads them.

``train`` and ``evaluate`` call :func:`verify_shards` on every shard of the splits they use, so a shard whose
bytes changed since it was written (a bad copy, a flipped bit on disk) stops the run with its name instead of
feeding silently wrong images or targets to a network. Reading every dataset once costs about one epoch's I/O.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from costmap_data.errors import CostmapDataError, ShardError


def verify_shards(paths: Iterable[Path | str], error: type[CostmapDataError] = ShardError) -> int:
    """Recompute every dataset digest of every shard in ``paths``; raise ``error`` naming the first corrupt one.

    Returns the number of shards checked.
    """
    import h5py

    from costmap_data.shards.validate import checksum_problems, quiet_filters

    checked = 0
    for path in sorted({Path(p) for p in paths}):
        try:
            with quiet_filters(), h5py.File(path, "r") as h5:
                problems = checksum_problems(path, h5)
        except OSError as err:
            problems = [f"{path}: cannot be opened ({str(err).splitlines()[0]})"]
        if problems:
            first = problems[0].removeprefix(f"{path}: ")
            more = f" (and {len(problems) - 1} more problem(s))" if len(problems) > 1 else ""
            raise error(f"a shard fails its checksum: {first}{more}", path=path,
                        hint="re-run the stage that wrote it (label), or copy the data folder again")
        checked += 1
    return checked
