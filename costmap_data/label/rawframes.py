"""Random access to one run's raw camera frames (``DATA/raw/<run>/frames-*.h5``) by global frame index.

The labeller reads the frames it labels through it (``images: copy``), the normalisation statistics read their
train frames through it, and :class:`~costmap_data.label.dataset.LabeledShard` reads a frame's image through it
when the labelled shards reference the raw shards (``images: reference``, the default).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


class RawFrames:
    """The numbered raw-frames shards of one run as one sequence of encoded images (global frame index)."""

    def __init__(self, raw_dir: Path) -> None:
        from costmap_data.shards import layout
        from costmap_data.shards.reader import list_shards, open_shard

        self.raw_dir = Path(raw_dir)
        self.shards = [open_shard(p, layout.RAW_FRAMES) for p in list_shards(raw_dir, layout.FRAMES)]
        self.starts = np.cumsum([0] + [s.frames for s in self.shards])

    @property
    def frames(self) -> int:
        """Frames of the run."""
        return int(self.starts[-1])

    @property
    def set_id(self) -> str:
        """The ``set_id`` of the run's raw shard set (one per extract of the run; ``""`` when it has no shards)."""
        return str(self.shards[0].attrs.get("set_id", "")) if self.shards else ""

    def images(self, indices: Sequence[int] | np.ndarray) -> list[bytes]:
        """Encoded bytes of frames ``indices`` (global, in any order): one read per shard and batch, not per frame.

        Raises ``IndexError`` for an index outside ``0..frames-1``."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.frames):
            raise IndexError(f"raw frame index out of range 0..{self.frames - 1} in {self.raw_dir}")
        out: list[bytes] = [b""] * len(idx)
        owner = np.searchsorted(self.starts, idx, side="right") - 1
        for k in np.unique(owner):
            pos = np.flatnonzero(owner == k)
            local = idx[pos] - self.starts[k]
            lo, hi = int(local.min()), int(local.max())
            if hi - lo + 1 == len(local) and np.all(np.diff(local) == 1):  # a contiguous run: one slice read
                got = self.shards[int(k)].read("image", slice(lo, hi + 1))
            else:
                got = self.shards[int(k)].read("image", local)
            for p, data in zip(pos, got, strict=True):  # bytes once: the writer's size, digest and write take
                out[int(p)] = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)  # them without copies
        return out

    def close(self) -> None:
        for s in self.shards:
            s.close()
