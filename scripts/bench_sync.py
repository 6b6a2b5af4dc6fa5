"""Benchmark of ``sync``: poses/s of the interpolation core and of the per-run refinements, against numpy's bare
``np.interp`` on the same stamps, measured in the same run.

A fabricated drive (an ellipse with roll, pitch and slip) gives a 50 Hz state estimate over ``--seconds`` and
camera stamps at 40 Hz; then it measures, best of ``--repeat``:

- floor: ``np.interp`` of the 3 position and 4 quaternion components at the camera stamps (7 calls: linear,
  no normalisation, no quality) — the least any interpolation of these samples costs;
- interpolate: :func:`costmap_data.sync.interp.interpolate` (cubic Hermite with velocities, slerp, angular
  velocity, bracketing gap and nearest-sample distance, no extrapolation);
- refine: the gyro-aided attitude (200 Hz IMU) and GPS-aided position (10 Hz) smoothers over the whole track;
- phase: the image-motion measurement of the offset estimate on 320x256 grey frames (pairs/s, against
  ``cv2.phaseCorrelate`` on the same pairs as its floor).

Prints poses/s and the ratios to the floor. Usage: ``python scripts/bench_sync.py [--seconds 600] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np


def best_of(fn: Callable[[], object], repeat: int) -> float:
    """Shortest wall time (s) of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=600.0, help="Length of the fabricated drive (s).")
    parser.add_argument("--repeat", type=int, default=3, help="Repetitions; the best is reported.")
    parser.add_argument("--frames", type=int, default=200, help="Image pairs for the phase-correlation figure.")
    args = parser.parse_args()

    from costmap_data.geometry.rotations import quat_from_rpy, quat_log_delta
    from costmap_data.sync.filter import GpsFixes
    from costmap_data.sync.interp import PoseTrack, interpolate
    from costmap_data.sync.refine import fuse_velocity_gps, gyro_smoothed_attitude

    def pos(t: np.ndarray) -> np.ndarray:
        th = 0.25 * t + 0.1 * np.sin(0.7 * t)
        return np.stack([20 * np.cos(th), 12 * np.sin(th), 0.2 * np.sin(0.3 * t)], axis=-1)

    def quat(t: np.ndarray) -> np.ndarray:
        v = (pos(t + 1e-4) - pos(t - 1e-4)) / 2e-4
        yaw = np.unwrap(np.arctan2(v[:, 1], v[:, 0])) + 0.03 * np.sin(1.3 * t)
        return quat_from_rpy(np.stack([0.05 * np.sin(0.9 * t), 0.03 * np.sin(1.1 * t), yaw], axis=-1))

    rng = np.random.default_rng(0)
    odom_ns = np.arange(0, int(args.seconds * 1e9), 20_000_000, dtype=np.int64)
    t = odom_ns * 1e-9
    track = PoseTrack(odom_ns, pos(t), quat(t), velocity=(pos(t + 1e-4) - pos(t - 1e-4)) / 2e-4)
    cam_ns = np.arange(7_000_000, odom_ns[-1], 25_000_000, dtype=np.int64)
    m = len(cam_ns)

    def floor() -> None:
        tq = cam_ns * 1e-9
        for k in range(3):
            np.interp(tq, t, track.position[:, k])
        for k in range(4):
            np.interp(tq, t, track.quaternion[:, k])

    t_floor = best_of(floor, args.repeat)
    t_interp = best_of(lambda: interpolate(track, cam_ns), args.repeat)
    print(f"drive {args.seconds:.0f} s: {len(odom_ns)} pose samples (50 Hz), {m} camera stamps (40 Hz)")
    print(f"floor  np.interp x7      {m / t_floor:12,.0f} poses/s")
    print(f"interpolate (Hermite+slerp+quality) {m / t_interp:12,.0f} poses/s  = {t_interp / t_floor:5.1f}x floor")

    imu_ns = np.arange(0, odom_ns[-1], 5_000_000, dtype=np.int64)
    gyro = quat_log_delta(quat(imu_ns * 1e-9 - 1e-5), quat(imu_ns * 1e-9 + 1e-5)) / 2e-5
    gyro += rng.normal(0, 0.01, gyro.shape)
    gps_ns = np.arange(3_000_000, odom_ns[-1], 100_000_000, dtype=np.int64)
    gps = GpsFixes(gps_ns, pos(gps_ns * 1e-9) + rng.normal(0, 0.01, (len(gps_ns), 3)),
                   np.full((len(gps_ns), 3), 0.01))
    t_att = best_of(lambda: gyro_smoothed_attitude(odom_ns, track.quaternion, imu_ns, gyro, 5.0), args.repeat)
    t_pos = best_of(lambda: fuse_velocity_gps(track, gps), args.repeat)
    total = t_att + t_pos + t_interp
    print(f"refine attitude (gyro, {len(imu_ns)} IMU samples) {t_att:6.2f} s; position (GPS RTS) {t_pos:6.2f} s")
    print(f"interpolate + refine     {m / total:12,.0f} poses/s  = {total / t_floor:5.0f}x floor "
          f"({args.seconds / total:,.0f}x real time)")

    import cv2

    from costmap_data.sync.offset import horizontal_shifts

    base = cv2.GaussianBlur(rng.uniform(0, 255, (256, 1600)).astype(np.float32), (0, 0), 1.5)
    frames = [np.ascontiguousarray(base[:, 3 * i:3 * i + 320]) for i in range(args.frames)]
    window = cv2.createHanningWindow((320, 256), cv2.CV_32F)

    def cv_floor() -> None:
        for a, b in zip(frames[:-1], frames[1:], strict=True):
            cv2.phaseCorrelate(a, b, window)

    t_cv = best_of(cv_floor, 1)
    t_ours = best_of(lambda: horizontal_shifts(frames, 1), 1)
    pairs = len(frames) - 1
    print(f"phase floor cv2.phaseCorrelate {pairs / t_cv:10,.0f} pairs/s (320x256)")
    print(f"phase ours (DFT-upsampled)     {pairs / t_ours:10,.0f} pairs/s  = {t_ours / t_cv:5.1f}x floor")


if __name__ == "__main__":
    main()
