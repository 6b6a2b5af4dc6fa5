"""Benchmark MPPI iterations per second at AutoRally's 1920 rollouts x 100 steps.

The floor is the rollout alone: the same T steps of K states through the model (its fastest path), without
sampling, costs, weights or the plan update. The ratio ``MPPI time / floor time`` is the price of the MPPI
bookkeeping; the absolute rates say whether the paper's 40 Hz control rate is reachable on this machine.

Each figure is the minimum over ``--iterations`` calls, both as wall time and as this process's CPU time
(``time.process_time``): on a machine shared with other jobs the CPU time is what the code costs, the wall time
what it got. The load average is printed beside them.

    .venv/bin/python scripts/bench_mppi.py [--rollouts 1920] [--horizon 100] [--iterations 15]
                                           [--dynamics nn,bicycle] [--threads 1] [--device cpu]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from costmap_data.control.config import MPPIConfig
from costmap_data.control.costs import MapCostSampler
from costmap_data.control.dynamics import AutoRallyNNDynamics, BicycleDynamics
from costmap_data.control.mppi import MPPI

NNET = Path(__file__).resolve().parents[1].parent / "shared" / "real" / "autorally" / "models"
NNET = NNET / "autorally_nnet_09_12_2018.npz"


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def corridor_map(device: torch.device) -> MapCostSampler:
    """A 35 m x 35 m raster at 20 px/m (Marietta's track_data.txt size) holding a straight 2.5 m wide track."""
    ppm = 20.0
    ys = -17.5 + (np.arange(700) + 0.5) / ppm
    values = np.minimum(np.abs(ys) / 1.25, 2.5)[:, None] * np.ones((1, 700))
    return MapCostSampler(values.astype(np.float32), -5.0, -17.5, ppm, device=device)


def time_it(fn, repeats: int, device: torch.device) -> tuple[float, float]:
    """(min wall seconds, min CPU seconds) per call of ``fn`` over ``repeats`` calls, after two warm-up calls."""
    for _ in range(2):
        fn()
    _sync(device)
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        _sync(device)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


def bench(name: str, dynamics, args: argparse.Namespace, device: torch.device) -> dict[str, tuple[float, float]]:
    cfg = MPPIConfig(rollouts=args.rollouts, horizon=args.horizon, threads=args.threads)
    mppi = MPPI(cfg, dynamics, device)
    cost_map = corridor_map(device)
    state = np.array([0.0, 0.1, 0.02, 0.0, 6.0, 0.0, 0.0])
    s_t = torch.tensor(state, dtype=torch.float32, device=device)

    with torch.no_grad():
        if args.threads:
            torch.set_num_threads(args.threads)
        t_cmd = time_it(lambda: mppi.command(state, cost_map), args.iterations, device)
        # Breakdown of one iteration; the floor is the rollout alone.
        controls = mppi.sample()
        t_sample = time_it(mppi.sample, args.iterations, device)
        t_roll = time_it(lambda: mppi.rollout(s_t, controls), args.iterations, device)
        states = mppi.rollout(s_t, controls)
        t_cost = time_it(lambda: mppi.evaluate(states, controls, cost_map), args.iterations, device)
    return {"name": name, "command": t_cmd, "sample": t_sample, "rollout": t_roll, "cost": t_cost,
            "floor": t_roll}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rollouts", type=int, default=1920)
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--iterations", type=int, default=15, help="timed calls per figure (median)")
    parser.add_argument("--dynamics", default="nn,bicycle", help="comma list of nn, bicycle, bicycle-compiled")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (0: leave torch's default)")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    args.threads = args.threads or None
    device = torch.device(args.device)

    models = {}
    for name in args.dynamics.split(","):
        if name == "nn":  # AutoRally's real-car network, else the shipped synth fit (same 6-32-32-4 shape)
            path = NNET
            if not path.is_file():
                from costmap_data.control.models import SHIPPED_NNET as path
            models[name] = AutoRallyNNDynamics.from_npz(path)
        elif name == "bicycle":
            models[name] = BicycleDynamics()
        elif name == "bicycle-compiled":
            models[name] = BicycleDynamics(compile=True)
        else:
            raise SystemExit(f"unknown dynamics {name!r}")

    where = torch.cuda.get_device_name(device) if device.type == "cuda" else f"{platform.processor() or 'cpu'}"
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"device: {device} ({where}), cores: {os.cpu_count()}, torch threads: {args.threads or 'default'}, "
          f"load average (1 min): {load:.1f}, torch {torch.__version__}")
    print(f"K = {args.rollouts} rollouts x T = {args.horizon} steps, min of {args.iterations} calls; "
          "wall (CPU time of this process)")
    header = (f"{'dynamics':<18}{'MPPI Hz':>16}{'floor Hz':>16}{'MPPI/floor':>12}"
              f"{'sample ms':>11}{'rollout ms':>12}{'cost ms':>9}{'command ms':>12}")
    print(header)
    for name, dyn in models.items():
        r = bench(name, dyn, args, device)
        (cw, cc), (fw, fc) = r["command"], r["floor"]
        print(f"{name:<18}{f'{1 / cw:.1f} ({1 / cc:.1f})':>16}{f'{1 / fw:.1f} ({1 / fc:.1f})':>16}"
              f"{cc / fc:>12.2f}{r['sample'][1] * 1e3:>11.2f}{r['rollout'][1] * 1e3:>12.2f}"
              f"{r['cost'][1] * 1e3:>9.2f}{cc * 1e3:>12.2f}")
    print("(ms columns and MPPI/floor: CPU time)")


if __name__ == "__main__":
    main()
