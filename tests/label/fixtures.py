"""Tiny labelling inputs written with the project's own shard writers: raw frames + synced poses of a run."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from costmap_data.geometry.rotations import quat_from_rot, rpy_from_rot
from costmap_data.shards import layout
from costmap_data.shards.writer import ShardSetWriter, write_file

START_NS = 1_700_000_000_000_000_000


def natural_jpeg(width: int, height: int, seed: int, quality: int = 90) -> bytes:
    """A JPEG of smooth gradients plus texture (compresses like a photo, not like noise)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[:height, :width] / max(width, height)
    img = np.dstack([120 + 80 * np.sin(6 * x + seed), 100 + 60 * np.cos(5 * y), 90 + 50 * x * y]).astype(np.float32)
    tex = cv2.GaussianBlur(rng.normal(0, 25, (height, width)).astype(np.float32), (0, 0), 2.0)
    img = np.clip(img + tex[..., None], 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return buf.tobytes()


def write_run(data: Path, run: str, poses: Sequence[np.ndarray], camera, jpeg_kb: int | None = None,
              usable: Sequence[bool] | None = None, images: Sequence[bytes] | None = None) -> None:
    """Write ``DATA/raw/<run>/frames-00000.h5`` and ``DATA/synced/<run>/poses.h5`` for the given poses."""
    n = len(poses)
    stamps = START_NS + np.arange(n, dtype=np.int64) * 25_000_000
    if images is None:
        quality = 90 if jpeg_kb is None else 95
        images = [natural_jpeg(camera.width, camera.height, k % 7, quality) for k in range(n)]
    with ShardSetWriter(data / "raw" / run, layout.FRAMES, "costmap-data/raw-frames", config={"test": True},
                        inputs=[], attrs={"topic": "/cam", "msgtype": "sensor_msgs/msg/CompressedImage",
                                          "frame_id": "cam"}) as w:
        for k in range(n):
            w.append({"stamp_ns": stamps[k], "header_stamp_ns": stamps[k], "log_time_ns": stamps[k],
                      "image": images[k], "image_format": "jpeg", "width": np.int32(camera.width),
                      "height": np.int32(camera.height)})
    rot = np.stack([p[:3, :3] for p in poses])
    ok = np.ones(n, bool) if usable is None else np.asarray(usable, bool)
    write_file(
        data / "synced" / run / layout.POSES, "costmap-data/synced", config={"test": True}, inputs=[],
        datasets={
            "stamp_ns": stamps, "frame_index": np.arange(n, dtype=np.int64),
            "position": np.stack([p[:3, 3] for p in poses]), "quaternion": quat_from_rot(rot),
            "rpy": rpy_from_rot(rot), "velocity_body": np.tile([5.0, 0.0], (n, 1)),
            "yaw_rate": np.zeros(n), "gap_ns": np.full(n, 20_000_000, np.int64),
            "nearest_ns": np.full(n, 5_000_000, np.int64), "gps_status": np.zeros(n, np.int8),
            "usable": ok, "reason": np.where(ok, 0, 1).astype(np.uint8),
        },
        attrs={"reason_codes": '{"0": "ok", "1": "gap_too_long"}', "camera_offset_ns": 0,
               "odom_to_map_rms_m": 0.01},
        frames=n,
    )
