#!/usr/bin/env python3
"""Benchmark of the labelling stage against its raw library floor, measured in the same run.

Floor: the bare OpenCV calls that any labeller of these targets must make per frame, one ``cv2.warpAffine``
(top-down 160x128 from the survey raster) and one ``cv2.warpPerspective`` (image-plane 160x128 through the
frame's flat-ground homography, the paper's method without lens distortion) of the 1-channel raster, at the
benchmark's own poses. Also shown: the same with ``cv2.remap`` for the image plane (what exact distortion needs).
Measured: (a) the target builder as the stage calls it (both targets, known masks, homographies, 64 poses a
call), (b) what the stage stores of them (float16 targets, bit-packed score and known masks), (c) the whole
``label_run`` as the stage calls it (rig and survey loaded once by the stage; targets, masks, HDF5 labelled shards
written and hashed; the images referenced in the raw shards, the default, and copied, ``--images copy``), and
(d) what moved to the reader (the loss masks, dilated per frame read), all frames/s and as ratios to the floor.
Every rate is CPU time of this process (``time.process_time``, all its threads), so a
shared machine slows the floor and the measured steps alike. Prints a Markdown table for BENCHMARKS.md.

    .venv/bin/python scripts/bench_label.py [--frames 400] [--repeat 3]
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
    ap.add_argument("--repeat", type=int, default=3, help="best of this many timings (each step, label_run too)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.label.fixtures

    from costmap_data.geometry.camera import save_camera_info_yaml
    from costmap_data.geometry.rig import default_rig, save_extrinsics
    from costmap_data.label.chunks import target_columns
    from costmap_data.label.config import ImageStorage, LabelConfig
    from costmap_data.label.label import LabelInputs, RunPlan, label_run
    from costmap_data.label.masks import loss_mask, score_mask, track_mask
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

    # Floor: the bare warps of the same sizes from the same raster, at the same poses.
    raster = np.clip(survey.costmap.channel0, 0, 1).astype(np.float32)
    a3 = np.vstack([raster_affine(survey.costmap), [0.0, 0.0, 1.0]])  # map (x, y, 1) -> raster (col, row, 1)
    out_k = np.asarray(builder.output_camera.K)
    td_affines, ip_homs, ip_maps = [], [], []
    for p in poses:
        # top-down: output pixel -> raster, as the builder composes it
        yaw = np.arctan2(p[1, 0], p[0, 0])
        mb = np.array([[np.cos(yaw), -np.sin(yaw), p[0, 3]], [np.sin(yaw), np.cos(yaw), p[1, 3]], [0, 0, 1]])
        res, (gw, gh) = cfg.td_resolution, cfg.td_size
        td = np.array([[0.0, -res, (gh - 1) * res], [-res, 0.0, (gw - 1) / 2 * res], [0.0, 0.0, 1.0]])
        td_affines.append((a3 @ mb @ td)[:2])
        # image plane: output pixel -> raster through the undistorted flat-ground homography
        h_map = np.asarray(builder.homographies(p)[0])
        ip_homs.append(a3 @ np.linalg.inv(out_k @ np.linalg.inv(builder.input_camera.K) @ h_map))
        pts, _ = builder.ground_points(p)
        ip_maps.append(((a3[0, 0] * pts[..., 0] + a3[0, 2]).astype(np.float32),
                        (a3[1, 1] * pts[..., 1] + a3[1, 2]).astype(np.float32)))
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP

    def floor_run() -> None:
        for m, h in zip(td_affines, ip_homs, strict=True):
            cv2.warpAffine(raster, m, (gw, gh), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
            cv2.warpPerspective(raster, h, cfg.output_size, flags=flags, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=1.0)

    def floor_remap_run() -> None:
        for m, (mapx, mapy) in zip(td_affines, ip_maps, strict=True):
            cv2.warpAffine(raster, m, (gw, gh), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
            cv2.remap(raster, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)

    built = [builder.build(p) for p in poses]
    stack = np.stack(poses)

    def targets_run() -> None:  # as label_chunk calls them: batches of 64 poses
        for a in range(0, len(stack), 64):
            builder.topdown_batch(stack[a:a + 64])
            builder.imageplane_batch(stack[a:a + 64])
            builder.homographies_batch(stack[a:a + 64])

    td = np.stack([b.topdown for b in built])
    td_known = np.stack([b.topdown_known for b in built])
    ip = np.stack([b.imageplane for b in built])
    ip_known = np.stack([b.imageplane_known for b in built])

    def masks_run() -> None:  # what label stores: float16 targets, bit-packed score and known masks
        for a in range(0, len(stack), 64):
            target_columns("topdown", td[a:a + 64], track_mask(td[a:a + 64], td_known[a:a + 64]), td_known[a:a + 64])
            target_columns("imageplane", ip[a:a + 64], track_mask(ip[a:a + 64], ip_known[a:a + 64]),
                           ip_known[a:a + 64])

    def loss_run() -> None:  # what the reader adds per frame read: the loss masks dilated from the score masks
        for b in built:
            for tgt, known in ((b.topdown, b.topdown_known), (b.imageplane, b.imageplane_known)):
                loss_mask(score_mask(tgt, known), cfg.loss_band_px)

    # best of --repeat, the steps interleaved so that a burst of load on the shared machine hits them alike
    steps = {"floor": floor_run, "floor_remap": floor_remap_run, "targets": targets_run, "masks": masks_run,
             "loss": loss_run}
    fps = dict.fromkeys(steps, 0.0)
    for _ in range(args.repeat):
        for name, fn in steps.items():
            t0 = time.process_time()
            fn()
            fps[name] = max(fps[name], len(poses) / (time.process_time() - t0))
    floor = fps["floor"]

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        cam_yaml, ext_yaml = root / "camera.yaml", root / "extrinsics.yaml"
        save_camera_info_yaml(rig.camera, cam_yaml)
        save_extrinsics(rig, ext_yaml)
        data = root / "DATA"
        write_run(data, "bench", poses, rig.camera, jpeg_kb=150)
        plan = RunPlan("bench", data / "synced" / "bench" / "poses.h5", data / "raw" / "bench", len(poses),
                       len(poses), None)
        whole = {ImageStorage.reference: 0.0, ImageStorage.copy: 0.0}
        size = {}
        for r in range(args.repeat):
            for mode in whole:
                out = root / f"out{r}{mode.value}"
                t0 = time.process_time()
                label_run(plan, LabelInputs(data, None, cam_yaml, ext_yaml), cfg.model_copy(update={"images": mode}),
                          out, rig=rig, survey=survey)
                whole[mode] = max(whole[mode], len(poses) / (time.process_time() - t0))
                size[mode] = sum(p.stat().st_size for p in out.glob("*.h5"))

    print(f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}, "
          f"OpenCV {cv2.__version__}, 1 OpenCV thread, {len(poses)} frames on the built-in track, best of "
          f"{args.repeat}")
    print("| step | frames/s | ratio to the bare warps |\n|---|---|---|")
    for name, rate in (("bare cv2.warpAffine + cv2.warpPerspective (floor)", floor),
                       ("bare cv2.warpAffine + cv2.remap", fps["floor_remap"]),
                       ("targets (topdown/imageplane/homographies_batch, 64 poses a call)", fps["targets"]),
                       ("stored masks: float16 targets, bit-packed score + known masks", fps["masks"]),
                       ("whole label_run, images referenced (default)", whole[ImageStorage.reference]),
                       ("whole label_run, `--images copy`", whole[ImageStorage.copy]),
                       ("reader side: loss masks dilated from the score masks, per frame read", fps["loss"])):
        print(f"| {name} | {rate:,.0f} | {rate / floor:.2f} |")
    for mode, nbytes in size.items():
        print(f"labelled shard bytes per frame, images {mode.value}: {nbytes / len(poses) / 1024:.1f} KiB")

if __name__ == "__main__":
    main()
