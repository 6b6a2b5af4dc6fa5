"""Benchmark the track stage: rasterising a survey, and sampling the cost map (what MPPI and the labeller do).

Figures are printed next to floors measured in the same run on the same sizes:

* rasterise (builtin track, bounds + margin at ``--ppm``) against two plain ``scipy.ndimage.distance_transform_edt``
  calls on a grid of the same size (the "simple distance-transform method": approximate distances to boundary
  pixels, no exact segment distances, no inside test);
* ``CostMap.sample`` (bilinear, bounds checks, outside value) of N random points against
  ``scipy.ndimage.map_coordinates(order=1)`` (bilinear, no bounds handling) and numpy's bare nearest-pixel
  gather ``channel0[row, col]`` of the same points (no interpolation, no checks).

Times are the best of ``--repeat`` runs (the machine is shared). Usage::

    .venv/bin/python scripts/bench_track.py                 # default sizes (~10 s on 2 cores)
    .venv/bin/python scripts/bench_track.py --ppm 10 --points 100000 --repeat 1
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def best_of(repeat: int, fn: Callable[[], Any]) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ppm", type=float, default=20.0, help="raster resolution, pixels per metre")
    parser.add_argument("--margin", type=float, default=5.0, help="raster margin around the track, metres")
    parser.add_argument("--points", type=int, default=384_000, help="points per sample call (MPPI: 2 x 1920 x 100)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per figure; the best is reported")
    args = parser.parse_args()

    from scipy import ndimage

    from costmap_data.track import builtin_track, rasterize_track

    track = builtin_track()
    _ = track.length  # the centreline is cached with the track; not part of rasterising
    cm = rasterize_track(track, args.ppm, args.margin)
    t_raster = best_of(args.repeat, lambda: rasterize_track(track, args.ppm, args.margin))

    seeds = np.ones(cm.shape, dtype=bool)
    seeds[cm.shape[0] // 2, :: max(1, cm.shape[1] // 50)] = False
    t_edt = best_of(args.repeat, lambda: (ndimage.distance_transform_edt(seeds), ndimage.distance_transform_edt(seeds)))

    rng = np.random.default_rng(0)
    x0, x1 = cm.x_bounds
    y0, y1 = cm.y_bounds
    xs = rng.uniform(x0 - 1.0, x1 + 1.0, args.points)
    ys = rng.uniform(y0 - 1.0, y1 + 1.0, args.points)
    t_sample = best_of(args.repeat, lambda: cm.sample(xs, ys))
    height, width = cm.shape
    cols = np.clip(((xs - x0) * cm.pixels_per_meter).astype(np.int64), 0, width - 1)
    rows = np.clip(((ys - y0) * cm.pixels_per_meter).astype(np.int64), 0, height - 1)
    t_gather = best_of(args.repeat, lambda: cm.channel0[rows, cols])
    fcol, frow = cm.to_pixel(xs, ys)
    t_mapc = best_of(
        args.repeat,
        lambda: ndimage.map_coordinates(cm.channel0, [frow, fcol], order=1, mode="nearest", prefilter=False),
    )

    print(f"raster {height} x {width} px at {args.ppm:g} px/m (builtin track, margin {args.margin:g} m)")
    print(f"  rasterize          {t_raster * 1e3:8.1f} ms   {t_raster / t_edt:6.1f} x  two scipy EDTs "
          f"({t_edt * 1e3:.1f} ms)")
    print(f"sample {args.points} points")
    print(f"  CostMap.sample     {t_sample * 1e3:8.1f} ms   {t_sample / t_mapc:6.1f} x  scipy map_coordinates "
          f"({t_mapc * 1e3:.1f} ms)   {t_sample / t_gather:6.1f} x  numpy gather ({t_gather * 1e3:.1f} ms)")
    print(f"  {args.points / t_sample / 1e6:.1f} M points/s")


if __name__ == "__main__":
    main()
