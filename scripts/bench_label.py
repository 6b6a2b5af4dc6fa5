#!/usr/bin/env python3
"""Benchmark of the labelling stage against its raw library floor, measured in the same run.

Floor: the bare OpenCV calls that any labeller of these targets must make per frame, one ``cv2.warpAffine``
(top-down 160x128 from the survey raster) and one ``cv2.remap`` (image-plane 160x128) of a 1-channel raster.
Measured: (a) the target builder (both targets, known masks, homographies), (b) + masks, (c) the whole
``label_run`` (targets, masks, JPEG pass-through from raw shards, HDF5 labelled shards written), all frames/s
and as ratios to the floor. Prints a Markdown table for BENCHMARKS.md.

    .venv/bin/python scripts/bench_label.py [--frames 400]
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=400)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.label.fixtures

    from costmap_data.geometry.camera import save_camera_info_yaml
    from costmap_data.geometry.rig import default_rig, save_extrinsics
    from costmap_data.label.config import LabelConfig
    from costmap_data.label.label import LabelInputs, RunPlan, label_run
    from costmap_data.label.masks import loss_mask, score_mask
    from costmap_data.label.targets import TargetBuilder, raster_affine
    from costmap_data.track import builtin_track, load_survey
    from tests.label.fixtures import write_run  # the test fixture writer: raw frames + synced poses

    survey = load_survey(None)
    rig = default_rig()
    cfg = LabelConfig(workers=1)
    builder = TargetBuilder(rig, survey.costmap, cfg)
    track = builtin_track()
    centre = track.centerline(0.1)
    idx = np.linspace(0, len(centre) - 2, args.frames).astype(int)
    poses = []
    for i in idx:
        d = centre[i + 1] - centre[i]
        yaw = np.arctan2(d[1], d[0])
        t = np.eye(4)
        t[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        t[:2, 3] = centre[i]
        poses.append(t)

    # Floor: the bare warps of the same sizes from the same raster.
    raster = np.clip(survey.costmap.channel0, 0, 1).astype(np.float32)
    m = raster_affine(survey.costmap)
    mapx = np.random.default_rng(0).uniform(0, raster.shape[1] - 1, (128, 160)).astype(np.float32)
    mapy = np.random.default_rng(1).uniform(0, raster.shape[0] - 1, (128, 160)).astype(np.float32)
    t0 = time.perf_counter()
    for _ in poses:
        cv2.warpAffine(raster, m, (160, 128), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        cv2.remap(raster, mapx, mapy, cv2.INTER_LINEAR)
    floor = len(poses) / (time.perf_counter() - t0)

    t0 = time.perf_counter()
    built = [builder.build(p) for p in poses]
    targets = len(poses) / (time.perf_counter() - t0)

    t0 = time.perf_counter()
    for b in built:
        for tgt, known in ((b.topdown, b.topdown_known), (b.imageplane, b.imageplane_known)):
            loss_mask(score_mask(tgt, known), cfg.loss_band_px)
    masks_only = len(poses) / (time.perf_counter() - t0)

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        cam_yaml, ext_yaml = root / "camera.yaml", root / "extrinsics.yaml"
        save_camera_info_yaml(rig.camera, cam_yaml)
        save_extrinsics(rig, ext_yaml)
        data = root / "DATA"
        write_run(data, "bench", poses, rig.camera, jpeg_kb=150)
        plan = RunPlan("bench", data / "synced" / "bench" / "poses.h5", data / "raw" / "bench", len(poses),
                       len(poses), None)
        t0 = time.perf_counter()
        label_run(plan, LabelInputs(data, None, cam_yaml, ext_yaml), cfg, root / "out")
        whole = len(poses) / (time.perf_counter() - t0)
        size = sum(p.stat().st_size for p in (root / "out").glob("*.h5"))

    print(f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}, "
          f"OpenCV {cv2.__version__}, 1 OpenCV thread, {len(poses)} frames on the built-in track")
    print("| step | frames/s | ratio to the bare warps |\n|---|---|---|")
    for name, fps in (("bare cv2.warpAffine + cv2.remap (floor)", floor), ("targets (TargetBuilder.build)", targets),
                      ("score + loss masks (both targets)", masks_only), ("whole label_run (incl. HDF5, JPEG)", whole)):
        print(f"| {name} | {fps:,.0f} | {fps / floor:.2f} |")
    print(f"labelled shard bytes per frame: {size / len(poses) / 1024:.1f} KiB")


if __name__ == "__main__":
    main()
