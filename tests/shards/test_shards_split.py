"""Property: any sequence of frames and batches splits into bounded shards that read back as the input."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from costmap_data.shards.layout import LABELED, SHARD
from costmap_data.shards.reader import list_shards, open_shard
from costmap_data.shards.writer import ShardSetWriter

ROW = 8 + 4 * 3  # stamp int64 + float32 (3,)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    sizes=st.lists(st.lists(st.integers(0, 300), min_size=1, max_size=5), min_size=1, max_size=4),
    max_bytes=st.integers(150, 1500),
    max_frames=st.one_of(st.none(), st.integers(1, 7)),
    buffer=st.integers(1, 2000),
)
def test_split_respects_bounds_and_preserves_order(
    sizes: list[list[int]], max_bytes: int, max_frames: int | None, buffer: int
) -> None:
    rng = np.random.default_rng(len(sizes))
    images = [bytes(rng.integers(0, 256, n, dtype=np.uint8)) for batch in sizes for n in batch]
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        k = 0
        with ShardSetWriter(folder, SHARD, LABELED, config={}, inputs=[], max_shard_bytes=max_bytes,
                            max_shard_frames=max_frames, buffer_bytes=buffer) as w:  # fmt: skip
            for batch in sizes:
                n = len(batch)
                stamps = np.arange(k, k + n, dtype=np.int64)
                vecs = np.repeat(stamps[:, None], 3, axis=1).astype(np.float32)
                if n == 1:
                    w.append({"stamp_ns": stamps[0], "v": vecs[0], "image": images[k]})
                else:
                    w.append_batch({"stamp_ns": stamps, "v": vecs, "image": images[k : k + n]})
                k += n
        got_images, got_stamps = [], []
        for p in list_shards(folder, SHARD, strict=True):
            s = open_shard(p)
            imgs = s.read("image")
            payload = sum(len(i) for i in imgs) + ROW * s.frames
            assert s.frames == len(imgs) >= 1
            assert payload <= max_bytes or s.frames == 1  # a single frame over the bound gets its own shard
            assert max_frames is None or s.frames <= max_frames
            assert s.attrs["frame_offset"] == len(got_stamps)
            got_images += imgs
            got_stamps += s.read("stamp_ns").tolist()
            np.testing.assert_array_equal(s.read("v")[:, 0], s.read("stamp_ns").astype(np.float32))
        assert got_images == images
        assert got_stamps == list(range(len(images)))
