#!/usr/bin/env python3
"""Benchmark of the dataset build, extract -> sync -> label, on make demo's world, against the stage floors.

The world is ``costmap-data synth W --runs 4 --duration 30 --camera-hz 40 --image-size 640x512 --format ros1
--seed 0 --workers 2`` (4,800 frames of 640x512 JPEG; written first when ``--world`` does not hold it yet; synth
is not part of the timing). Each stage runs as the user runs it, one ``costmap-data`` process each, with
``--workers N`` (sync and label too). Measured per stage: wall time and CPU time (the process and every worker
process it waited for, ``RUSAGE_CHILDREN``).

Floors, measured in the same run on the same data, in CPU seconds of this process:

- extract: plain rosbags iteration over every message of the 4 bags (``AnyReader.messages()``, raw bytes);
- sync: ``np.interp`` of the 7 pose components (position, quaternion) of every run at its camera stamps;
- label: the bare per-frame warps, one ``cv2.warpAffine`` (top-down) and one ``cv2.warpPerspective``
  (image plane) of the survey raster at 160x128 for every frame.

Prints frames/s end to end (wall and CPU per core), each stage's share, and the ratio of the summed floors to the
pipeline's CPU time. ``--ray`` also times the stages with ``--executor ray --ray-address`` of a standing one-node
Ray cluster started here (its worker processes are not children of the stages: compare wall times only), and
Ray's start-up and overhead per task (empty tasks, private cluster).

``--source A B`` times other checkouts of the package (e.g. ``git archive`` copies of two commits) with each
worker count, back to back, for a before/after in one run (``--no-local`` leaves this checkout out). On a shared
machine read the CPU columns: "2-core bound" is the frames/s if both cores were busy with the stages throughout.

    .venv/bin/python scripts/bench_pipeline.py [--world /tmp/w] [--workers 1 2] [--source OLD NEW] [--ray]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CLI = str(Path(sys.executable).with_name("costmap-data"))
SYNTH = ["--runs", "4", "--duration", "30", "--camera-hz", "40", "--image-size", "640x512", "--format", "ros1",
         "--seed", "0", "--workers", "2"]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


SOURCE: Path | None = None
"""``--source``: run the stages from another checkout of the package (e.g. an older commit) for a before/after."""


def run_stage(args: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) of one ``costmap-data`` command and the worker processes it waited for."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [CLI]
    if SOURCE is not None:
        cmd = [sys.executable, "-c", "from costmap_data.cli.main import main; main()"]
        env["PYTHONPATH"] = str(SOURCE)
    cpu0, t0 = _children_cpu(), time.perf_counter()
    res = subprocess.run([*cmd, *args], capture_output=True, text=True, env=env, cwd=SOURCE or REPO)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(args[:2])} failed ({res.returncode}):\n{res.stdout}\n{res.stderr}")
    return wall, cpu


def pipeline(world: Path, data: Path, workers: int, extra: list[str]) -> dict[str, tuple[float, float]]:
    shutil.rmtree(data, ignore_errors=True)
    survey, rig = world / "survey" / "track.geojson", world / "rig"
    w = ["--workers", str(workers)]
    return {
        "extract": run_stage(["extract", str(world / "bags"), "--out", str(data), *w, *extra]),
        "sync": run_stage(["sync", str(data), "--survey", str(survey), "--extrinsics", str(rig / "extrinsics.yaml"),
                           *w, *extra]),
        "label": run_stage(["label", str(data), "--survey", str(survey), "--camera", str(rig / "camera.yaml"),
                            "--extrinsics", str(rig / "extrinsics.yaml"), *w, *extra]),
    }


def floors(world: Path, data: Path) -> dict[str, float]:
    """CPU seconds of the three stage floors (see the module docstring) on the pipeline's own data."""
    import cv2
    from rosbags.highlevel import AnyReader

    from costmap_data.shards.reader import open_shard
    from costmap_data.track import load_survey

    cv2.setNumThreads(1)
    out = {}
    t = time.process_time()
    for bag in sorted((world / "bags").glob("*.bag")):
        with AnyReader([bag]) as reader:
            for _conn, _stamp, _raw in reader.messages():
                pass
    out["extract"] = time.process_time() - t

    runs = sorted((data / "synced").glob("*/poses.h5"))
    tracks = []
    for p in runs:
        with open_shard(p, "costmap-data/synced") as s:
            tracks.append((s["stamp_ns"][:], s["position"][:], s["quaternion"][:]))
    t = time.process_time()
    for stamps, pos, quat in tracks:
        x = stamps.astype(np.float64)
        grid = x[::2]  # any pose-sample grid: the floor is the interpolation itself
        for c in range(3):
            np.interp(x, grid, pos[::2, c])
        for c in range(4):
            np.interp(x, grid, quat[::2, c])
    out["sync"] = time.process_time() - t

    raster = np.clip(load_survey(world / "survey" / "track.geojson").costmap.channel0, 0, 1).astype(np.float32)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    frames = sum(len(s) for s, _, _ in tracks)
    rng = np.random.default_rng(0)
    t = time.process_time()
    for _ in range(frames):
        yaw = rng.uniform(-np.pi, np.pi)
        cx, cy = raster.shape[1] / 2, raster.shape[0] / 2
        m = np.array([[np.cos(yaw), -np.sin(yaw), cx], [np.sin(yaw), np.cos(yaw), cy]])
        cv2.warpAffine(raster, m, (160, 128), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
        h = np.array([[m[0, 0], m[0, 1], m[0, 2]], [m[1, 0], m[1, 1], m[1, 2]], [1e-4, 2e-4, 1.0]])
        cv2.warpPerspective(raster, h, (160, 128), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
    out["label"] = time.process_time() - t
    return out


def ray_overhead(tasks: int = 200) -> tuple[float, float]:
    """(start-up s, seconds per empty task) of a private local Ray cluster on this machine."""
    import ray

    t = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    start = time.perf_counter() - t

    @ray.remote(num_cpus=1)
    def noop(x: int) -> int:
        return x

    ray.get([noop.remote(i) for i in range(8)])  # workers up
    t = time.perf_counter()
    ray.get([noop.remote(i) for i in range(tasks)])
    per_task = (time.perf_counter() - t) / tasks
    ray.shutdown()
    return start, per_task


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", type=Path, default=Path(tempfile.gettempdir()) / "bench-pipeline-world")
    ap.add_argument("--workers", type=int, nargs="+", default=[2], help="worker counts to time (e.g. 1 2)")
    ap.add_argument("--ray", action="store_true", help="also run the stages with --executor ray (local cluster)")
    ap.add_argument("--source", type=Path, nargs="+", default=[], help="time these checkouts' packages first (e.g. "
                    "worktrees of older commits), in the same run")
    ap.add_argument("--no-local", action="store_true", help="time only the --source checkouts")
    args = ap.parse_args()
    world = args.world
    if not (world / "bags").is_dir():
        print(f"writing make demo's world into {world} (not timed) ...", flush=True)
        subprocess.run([CLI, "synth", "--out", str(world), *SYNTH], check=True)
    load = os.getloadavg()
    print(f"uptime load average: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory(prefix="bench-pipeline-") as tmp:
        data = Path(tmp) / "data"
        runs: dict[str, dict[str, tuple[float, float]]] = {}
        global SOURCE
        for w in args.workers:  # interleaved: each worker count runs every checkout back to back
            for source in args.source:
                SOURCE = source.resolve()
                runs[f"{source.name}, {w} worker(s)"] = pipeline(world, data, w, [])
            SOURCE = None
            if not args.no_local:
                runs[f"local, {w} worker(s)"] = pipeline(world, data, w, [])
        if args.ray:
            from ray.cluster_utils import Cluster

            cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": args.workers[-1],
                                                                     "include_dashboard": False})
            try:
                runs[f"ray (standing local cluster, {args.workers[-1]} CPUs)"] = pipeline(
                    world, data, args.workers[-1], ["--executor", "ray", "--ray-address", cluster.address])
            finally:
                cluster.shutdown()
        fl = floors(world, data)
        frames = sum(len(open_shard_frames(p)) for p in sorted((data / "synced").glob("*/poses.h5")))
    floor_total = sum(fl.values())
    print(f"frames: {frames}; floors (CPU s): " + ", ".join(f"{k} {v:.2f}" for k, v in fl.items())
          + f", sum {floor_total:.2f}")
    print("| run | extract wall / CPU s | sync wall / CPU s | label wall / CPU s | total wall s | frames/s (wall) "
          "| CPU s | frames/s per core (CPU) | 2-core bound frames/s | floors / CPU |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, st in runs.items():
        wall = sum(v[0] for v in st.values())
        cpu = sum(v[1] for v in st.values())
        cells = " | ".join(f"{st[k][0]:.1f} / {st[k][1]:.1f}" for k in ("extract", "sync", "label"))
        print(f"| {name} | {cells} | {wall:.1f} | {frames / wall:,.0f} | {cpu:.1f} | {frames / cpu:,.0f} | "
              f"{2 * frames / cpu:,.0f} | {floor_total / cpu:.3f} |")
    if args.ray:
        start, per_task = ray_overhead()
        print(f"ray: private local cluster start {start:.1f} s, {per_task * 1e3:.2f} ms per empty task")
    load = os.getloadavg()
    print(f"uptime load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


def open_shard_frames(path: Path) -> np.ndarray:
    from costmap_data.shards.reader import open_shard

    with open_shard(path, "costmap-data/synced") as s:
        return s["usable"][:]


if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
    main()
