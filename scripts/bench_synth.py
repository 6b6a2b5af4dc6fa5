"""Benchmark of ``synth``: camera frames/s of the whole run (simulate + measure + render + JPEG + bag write),
as a ratio against JPEG-encoding the same frames alone, measured in the same process.

    .venv/bin/python scripts/bench_synth.py [--size 1280x1024] [--seconds 3] [--format ros1] [--quality 90]

Prints one table: the floor (cv2.imencode of the rendered frames), rendering alone, and the full run per format.
Figures are per CPU second of this process (``time.process_time``: on a shared machine wall time depends on the
other jobs); wall-clock frames/s are printed beside them for reference.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1280x1024", help="image WIDTHxHEIGHT")
    parser.add_argument("--seconds", type=float, default=3.0, help="run length (s) at --hz")
    parser.add_argument("--hz", type=float, default=40.0, help="camera rate")
    parser.add_argument("--quality", type=int, default=90, help="JPEG quality")
    parser.add_argument("--formats", default="ros1,ros2,mcap", help="comma-separated bag formats to time")
    args = parser.parse_args(argv)

    import cv2

    from costmap_data.cli.common import parse_size
    from costmap_data.geometry.rotations import pose_matrix
    from costmap_data.sim.bagwriter import encode_jpeg
    from costmap_data.sim.render import Appearance
    from costmap_data.sim.synth import (
        _APPEARANCE,
        _RENDER,
        SynthConfig,
        _run_rng,
        build_world,
        drive,
        measure,
        run_plan,
        synth_run,
    )

    cv2.setNumThreads(1)
    w, h = parse_size(args.size)
    base = SynthConfig(runs=1, duration_s=args.seconds, camera_hz=args.hz, image_size=(w, h),
                       jpeg_quality=args.quality)
    t = time.perf_counter()
    world = build_world(base)
    renderer = world.renderer()
    setup_s = time.perf_counter() - t

    # the frames of run 0, rendered once (timed) and JPEG-encoded alone (the floor, timed separately)
    _, direction, speed = run_plan(base, 0)
    traj = drive(world, base, 0, direction, speed)
    log = measure(world, base, 0, traj)
    poses = pose_matrix(*_truth_pose(traj, log.camera.capture_ns))
    appearance = Appearance.sample(_run_rng(base.seed, 0, _APPEARANCE))
    render_s = encode_s = render_w = encode_w = 0.0
    nbytes = 0
    for k in range(len(poses)):
        t, tw = time.process_time(), time.perf_counter()
        img = renderer.render(poses[k], appearance, _run_rng(base.seed, 0, _RENDER, k))
        t1, tw1 = time.process_time(), time.perf_counter()
        nbytes += len(encode_jpeg(img, args.quality))
        t2, tw2 = time.process_time(), time.perf_counter()
        render_s, render_w = render_s + t1 - t, render_w + tw1 - tw
        encode_s, encode_w = encode_s + t2 - t1, encode_w + tw2 - tw1
    n = len(poses)
    floor_fps = n / encode_s
    rows = [("jpeg encode alone (floor)", floor_fps, 1.0, n / encode_w),
            ("render alone", n / render_s, n / render_s / floor_fps, n / render_w)]
    tmp = Path(tempfile.mkdtemp(prefix="bench_synth_"))
    try:
        for fmt in args.formats.split(","):
            cfg = SynthConfig.model_validate({**base.model_dump(), "format": fmt})
            t, tw = time.process_time(), time.perf_counter()
            summary = synth_run(tmp / fmt, world, cfg, 0, renderer)
            full_s, full_w = time.process_time() - t, time.perf_counter() - tw
            fps = summary.frames / full_s
            rows.append((f"full run, {fmt} (sim+sensors+render+jpeg+write)", fps, fps / floor_fps,
                         summary.frames / full_w))
    finally:
        shutil.rmtree(tmp)
    print(f"synth benchmark: {w}x{h}, {n} frames ({args.seconds:g} s at {args.hz:g} Hz), JPEG q{args.quality}, "
          f"mean {nbytes / n / 1024:.0f} KiB/frame; world setup {setup_s:.1f} s wall; 1 process, cv2 1 thread")
    print(f"{'what':<52} {'frames/CPU-s':>12} {'x floor':>8} {'frames/wall-s':>14}")
    for name, fps, ratio, wall in rows:
        print(f"{name:<52} {fps:12.1f} {ratio:8.3f} {wall:14.1f}")
    return 0


def _truth_pose(traj: object, capture_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sampled = traj.sample(capture_ns)  # type: ignore[attr-defined]
    return sampled.position, sampled.rpy


if __name__ == "__main__":
    sys.exit(main())
