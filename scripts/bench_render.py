"""Benchmark of the camera renderer (``costmap_data.sim.render``) against the raw OpenCV floor, in the same run.

On one core (``cv2.setNumThreads(1)``), for the builtin track and the default rig (Flea3, exact plumb_bob), at
1280x1024 and 640x512, measures per frame:

- floor: one ``cv2.remap`` of a full BGR frame from a 2-cm ground texture through a float32 map (a single texture
  lookup per pixel: any per-pixel renderer pays at least this), and one ``cv2.imencode`` JPEG (q 90) of the frame;
- render: :meth:`Renderer.render` along the centreline (the poses change every frame), CPU time (robust to the
  other load on a shared machine; the ratios use it) and wall time;
- one-off costs: per-pixel rays, the ground albedo pyramid.

Prints ms per frame and ratios render / remap floor and render / JPEG encode.
Usage: ``python scripts/bench_render.py [--frames N]``.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np


def _timed(fn, n: int) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """(wall ms, CPU ms) per call of ``fn(i)`` over ``n`` calls, after one warm-up call."""
    fn(0)
    w0, c0 = time.perf_counter(), time.process_time()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - w0) / n * 1e3, (time.process_time() - c0) / n * 1e3


def _measure(size: tuple[int, int], scene: dict, frames: int) -> None:  # type: ignore[type-arg]
    from costmap_data.geometry.camera import CameraModel
    from costmap_data.geometry.rig import Rig
    from costmap_data.sim.render import Renderer

    base = scene["rig"]
    poses, app, rng = scene["poses"], scene["appearance"], scene["rng"]
    t0 = time.perf_counter()
    cam = CameraModel(base.camera.width, base.camera.height, base.camera.K, base.camera.D)  # fresh ray cache
    cam.pixel_rays(*size)
    t_rays = time.perf_counter() - t0
    rig = Rig(cam, base.base_T_camera, base.base_T_imu, base.base_T_gps)
    t0 = time.perf_counter()
    r = Renderer(rig, scene["track"], scene["costmap"], scene["world"], image_size=size)
    t_init = time.perf_counter() - t0
    w, h = size
    tex = r.ground.levels[0]
    gen = np.random.default_rng(0)
    m = np.stack([gen.uniform(0, tex.shape[1] - 1, (h, w)), gen.uniform(0, tex.shape[0] - 1, (h, w))], -1)
    m = cv2.GaussianBlur(m.astype(np.float32), (0, 0), 25.0)  # smooth, coherent lookups like a real view
    frame = r.render(poses[0], app, rng)
    _, remap_ms = _timed(lambda i: cv2.remap(tex, m, None, cv2.INTER_LINEAR), frames)
    _, jpeg_ms = _timed(lambda i: cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 90]), frames)
    wall_ms, cpu_ms = _timed(lambda i: r.render(poses[i % len(poses)], app, rng), frames)
    print(f"{w}x{h:<5} {t_rays:7.2f} {t_init:7.2f} {remap_ms:9.2f} {jpeg_ms:8.2f} {cpu_ms:7.2f} "
          f"{wall_ms:8.2f} {cpu_ms / remap_ms:7.2f} {cpu_ms / jpeg_ms:6.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40, help="frames per measurement")
    args = parser.parse_args()
    cv2.setNumThreads(1)

    from costmap_data.geometry.rig import default_rig
    from costmap_data.geometry.rotations import pose_matrix
    from costmap_data.sim.render import Appearance, World
    from costmap_data.track.builtin import builtin_track
    from costmap_data.track.rasterize import rasterize_track

    track = builtin_track()
    cl = track.centerline(0.05)
    heading = np.arctan2(*(np.roll(cl, -4, axis=0) - cl).T[::-1])
    scene = {
        "track": track, "costmap": rasterize_track(track), "world": World.generate(track, 0), "rig": default_rig(),
        "poses": [pose_matrix([cl[i, 0], cl[i, 1], 0.0], [0.0, 0.0, heading[i]]) for i in range(0, len(cl), 7)],
        "appearance": Appearance.sample(np.random.default_rng(1)), "rng": np.random.default_rng(2),
    }
    print("per-frame figures are CPU ms of this process (robust to other load); wall ms for reference")
    print(f"{'size':>10} {'rays s':>7} {'init s':>7} {'remap ms':>9} {'jpeg ms':>8} {'render':>7} "
          f"{'wall ms':>8} {'/remap':>7} {'/jpeg':>6}")
    for size in ((1280, 1024), (640, 512)):
        _measure(size, scene, args.frames)


if __name__ == "__main__":
    main()
