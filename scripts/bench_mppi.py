"""Benchmark MPPI iterations per second at AutoRally's 1920 rollouts x 100 steps.

The floor is the bare tensor arithmetic of the same rollouts: the same number of dynamics evaluations (T steps of K
states) as straight tensor ops, without sampling, clamping, costs, weights or the plan update. The ratio
``MPPI time / floor time`` is the price of the MPPI bookkeeping; the absolute rates say whether the paper's 40 Hz
control rate is reachable on this machine.

    .venv/bin/python scripts/bench_mppi.py [--rollouts 1920] [--horizon 100] [--iterations 20]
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


def time_it(fn, repeats: int, device: torch.device) -> float:
    """Median seconds per call of ``fn`` over ``repeats`` calls (after two warm-up calls)."""
    for _ in range(2):
        fn()
    _sync(device)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench(name: str, dynamics, args: argparse.Namespace, device: torch.device) -> dict[str, float]:
    cfg = MPPIConfig(rollouts=args.rollouts, horizon=args.horizon, threads=args.threads)
    mppi = MPPI(cfg, dynamics, device)
    cost_map = corridor_map(device)
    state = np.array([0.0, 0.1, 0.02, 0.0, 6.0, 0.0, 0.0])
    s_t = torch.tensor(state, dtype=torch.float32, device=device)

    with torch.no_grad():
        if args.threads:
            torch.set_num_threads(args.threads)
        t_cmd = time_it(lambda: mppi.command(state, cost_map), args.iterations, device)

        # Breakdown of one iteration.
        controls = mppi.sample()
        t_sample = time_it(mppi.sample, args.iterations, device)
        t_roll = time_it(lambda: mppi.rollout(s_t, controls), args.iterations, device)
        states = mppi.rollout(s_t, controls)
        t_cost = time_it(lambda: mppi.evaluate(states, controls, cost_map), args.iterations, device)

        # Floor: T dynamics evaluations of K states as straight tensor ops.
        ctrl = [c.contiguous() for c in controls.unbind(0)]
        s0 = s_t.expand(args.rollouts, 7).contiguous()

        def floor() -> None:
            s = s0
            for u in ctrl:
                s = dynamics.step(s, u, cfg.dt)

        t_floor = time_it(floor, args.iterations, device)
    return {"name": name, "command": t_cmd, "sample": t_sample, "rollout": t_roll, "cost": t_cost, "floor": t_floor}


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
        if name == "nn":
            if not NNET.is_file():
                print(f"skipping nn: {NNET} not present")
                continue
            models[name] = AutoRallyNNDynamics.from_npz(NNET)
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
    print(f"K = {args.rollouts} rollouts x T = {args.horizon} steps, median of {args.iterations} calls")
    header = (f"{'dynamics':<18}{'MPPI Hz':>9}{'floor Hz':>10}{'MPPI/floor':>12}"
              f"{'sample ms':>11}{'rollout ms':>12}{'cost ms':>9}{'command ms':>12}")
    print(header)
    for name, dyn in models.items():
        r = bench(name, dyn, args, device)
        print(f"{name:<18}{1 / r['command']:>9.1f}{1 / r['floor']:>10.1f}{r['command'] / r['floor']:>12.2f}"
              f"{r['sample'] * 1e3:>11.2f}{r['rollout'] * 1e3:>12.2f}{r['cost'] * 1e3:>9.2f}"
              f"{r['command'] * 1e3:>12.2f}")


if __name__ == "__main__":
    main()
