"""Tiny contract-conforming shards of every kind (docs/ARCHITECTURE.md "Files between stages")."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from costmap_data.shards.layout import (
    FRAMES,
    LABELED,
    POSES,
    RAW_FRAMES,
    RAW_SERIES,
    SERIES,
    SHARD,
    SYNCED,
    TRUTH,
    TRUTH_SCHEMA,
)
from costmap_data.shards.writer import ShardSetWriter, write_file

CFG = {"stage": "test", "value": 1}


def jpeg_bytes(seed: int, w: int = 64, h: int = 48) -> bytes:
    """A small real JPEG (smooth gradient + texture)."""
    import cv2

    yy, xx = np.mgrid[0:h, 0:w]
    rng = np.random.default_rng(seed)
    img = np.stack([xx * 4, yy * 5, (xx + yy) * 2], axis=-1).astype(np.float32)
    img += rng.normal(0, 6, img.shape)
    ok, buf = cv2.imencode(".jpg", np.clip(img, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


def raw_frames(folder: Path, n: int = 5, max_frames: int | None = 2) -> list[Path]:
    attrs = {"topic": "/camera/image_raw/compressed", "msgtype": "sensor_msgs/msg/CompressedImage", "frame_id": "cam"}
    with ShardSetWriter(
        folder, FRAMES, RAW_FRAMES, config=CFG, inputs=[], attrs=attrs, max_shard_frames=max_frames
    ) as w:
        for i in range(n):
            stamp = 1_000_000_000 + i * 25_000_000
            w.append(
                {
                    "stamp_ns": np.int64(stamp),
                    "header_stamp_ns": np.int64(stamp),
                    "log_time_ns": np.int64(stamp + 1000),
                    "image": jpeg_bytes(i),
                    "image_format": "jpeg",
                    "width": np.int32(64),
                    "height": np.int32(48),
                }
            )
    return sorted(folder.glob("frames-*.h5"))


def series(folder: Path) -> Path:
    n, m = 6, 3
    src = {"msgtype": "x", "frame_id": "base_link"}
    groups = {
        "imu": {
            "stamp_ns": np.arange(n, dtype=np.int64),
            "orientation": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
            "angular_velocity": np.zeros((n, 3)),
            "linear_acceleration": np.zeros((n, 3)),
            "orientation_covariance": np.zeros((n, 9)),
            "angular_velocity_covariance": np.zeros((n, 9)),
            "linear_acceleration_covariance": np.zeros((n, 9)),
        },
        "gps": {
            "stamp_ns": np.arange(m, dtype=np.int64),
            "latitude": np.full(m, 33.77),
            "longitude": np.full(m, -84.4),
            "altitude": np.zeros(m),
            "status": np.zeros(m, np.int8),
            "service": np.ones(m, np.uint16),
            "position_covariance": np.zeros((m, 9)),
            "position_covariance_type": np.zeros(m, np.uint8),
        },
        "camera_info": {
            "stamp_ns": np.arange(2, dtype=np.int64),
            "width": np.full(2, 1280, np.int32),
            "height": np.full(2, 1024, np.int32),
            "K": np.zeros((2, 9)),
            "D": np.zeros((2, 5)),
            "R": np.zeros((2, 9)),
            "P": np.zeros((2, 12)),
        },
    }
    group_attrs = {
        "imu": {"topic": "/imu", **src},
        "gps": {"topic": "/gps", **src},
        "camera_info": {"topic": "/camera_info", "distortion_model": "plumb_bob", **src},
    }
    return write_file(folder / SERIES, RAW_SERIES, config=CFG, inputs=[], groups=groups, group_attrs=group_attrs)


def synced(folder: Path, n: int = 4) -> Path:
    datasets = {
        "stamp_ns": np.arange(n, dtype=np.int64),
        "frame_index": np.arange(n, dtype=np.int64),
        "position": np.zeros((n, 3)),
        "quaternion": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        "rpy": np.zeros((n, 3)),
        "velocity_body": np.zeros((n, 2)),
        "yaw_rate": np.zeros(n),
        "gap_ns": np.full(n, 5_000_000, np.int64),
        "nearest_ns": np.full(n, 1_000_000, np.int64),
        "gps_status": np.zeros(n, np.int8),
        "usable": np.ones(n, bool),
        "reason": np.zeros(n, np.uint8),
    }
    path = write_file(
        folder / POSES, SYNCED, config=CFG, inputs=[], datasets=datasets,
        attrs={"camera_offset_ns": 12_000_000, "odom_to_map_rms_m": 0.05},
        dataset_attrs={"reason": {"reason_codes": json.dumps({"0": "ok", "1": "gap"})}},
    )  # fmt: skip
    return path


def labeled(folder: Path, n: int = 3, h: int = 128, w: int = 160, max_frames: int | None = None) -> list[Path]:
    from costmap_data.label.chunks import mask_attrs, target_columns

    attrs = {"run": "run1", "input_size": [640, 512], "output_size": [w, h], "td_resolution": 0.1,
             "raw_frames": "../raw", "raw_set_id": ""}
    rng = np.random.default_rng(0)
    ones = np.ones((1, h, w), np.uint8)
    with ShardSetWriter(folder, SHARD, LABELED, config={**CFG, "loss_band_px": 10}, inputs=[], attrs=attrs,
                        max_shard_frames=max_frames, dataset_attrs=mask_attrs(w, w)) as w_:
        for i in range(n):
            grid = rng.random((h, w)).astype(np.float16)
            mask = (grid < 0.5).astype(np.uint8)
            w_.append(
                {
                    "stamp_ns": np.int64(i),
                    "frame_index": np.int64(i),
                    "image": jpeg_bytes(i),
                    **{k: v[0] for k, v in target_columns("topdown", grid[None], mask[None], ones).items()},
                    **{k: v[0] for k, v in target_columns("imageplane", grid[None], mask[None], ones).items()},
                    "img_H_map": np.eye(3),
                    "img_H_base": np.eye(3),
                    "position": np.zeros(3),
                    "quaternion": np.array([0.0, 0.0, 0.0, 1.0]),
                    "rpy": np.zeros(3),
                    "velocity_body": np.zeros(2),
                    "yaw_rate": 0.0,
                    "gap_ns": np.int64(1000),
                    "gps_status": np.int8(0),
                }
            )
    return sorted(folder.glob("shard-*.h5"))


def truth(folder: Path, run: str = "run1") -> Path:
    def group(n: int) -> dict[str, np.ndarray]:
        return {
            "stamp_ns": np.arange(n, dtype=np.int64),
            "position": np.zeros((n, 3)),
            "quaternion": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
            "rpy": np.zeros((n, 3)),
            "velocity_body": np.zeros((n, 3)),
            "angular_velocity_body": np.zeros((n, 3)),
            "steering": np.zeros(n),
            "throttle": np.zeros(n),
        }

    return write_file(
        folder / TRUTH.format(run=run), TRUTH_SCHEMA, config=CFG, inputs=[],
        groups={"camera": group(4), "imu": group(32)}, attrs={"camera_offset_ns": 3_000_000, "seed": 7},
    )  # fmt: skip
