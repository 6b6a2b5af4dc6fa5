"""Fit a dynamics network of AutoRally's 6-32-32-4 shape to logged synthetic driving (``costmap-data fit-dynamics``).

The paper's controller planned with a network learned from the real car's logs; this is the same for the
synthetic world. Inputs are read from synth truth files (``SYNTH_OUT/truth/*.h5``, the 200 Hz ``imu`` group): roll
(``rpy``), body velocities ``vx, vy``, yaw rate (body z rate) and the logged steering and throttle. A sample is a
state at time t, the mean control over ``[t, t + dt)`` and the finite-difference derivative
``(s(t + dt) - s(t)) / dt`` of (roll, vx, vy, yaw rate): exactly what MPPI's Euler step ``s += f(s, u) dt``
needs. The network (tanh, trained on standardised inputs and outputs with Adam) is saved with the
standardisation folded into its first and last layers, in AutoRally's file format and sign conventions, so
:meth:`costmap_data.control.dynamics.AutoRallyNNDynamics.from_npz` reads it like AutoRally's own file.

Reported (and saved beside the npz as JSON): the one-step RMSE of each derivative, and the error after a 1.5 s
open-loop rollout with the logged controls from starts every 0.5 s, on held-out data (the last truth file, or
the last 20 % of a single one).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import ControlError, InputError

HIDDEN = (32, 32)


@dataclass
class Logged:
    """One run's driving at 200 Hz: ``state`` (N, 7) in the rollout convention, ``control`` (N, 2)."""

    name: str
    state: np.ndarray
    control: np.ndarray
    hz: float


def read_logged(path: Path) -> Logged:
    """The state and controls of one truth file."""
    from costmap_data.sim.truth import read_truth

    imu = read_truth(path).imu
    t = np.asarray(imu["stamp_ns"], dtype=np.float64) * 1e-9
    if len(t) < 100:
        raise InputError(f"truth file has only {len(t)} imu samples", path=path)
    hz = float(round(1.0 / np.median(np.diff(t))))
    pos, rpy = np.asarray(imu["position"]), np.asarray(imu["rpy"])
    vel, ang = np.asarray(imu["velocity_body"]), np.asarray(imu["angular_velocity_body"])
    yaw = np.unwrap(rpy[:, 2])
    state = np.stack([pos[:, 0], pos[:, 1], yaw, rpy[:, 0], vel[:, 0], vel[:, 1], ang[:, 2]], axis=1)
    control = np.stack([imu["steering"], imu["throttle"]], axis=1).astype(np.float64)
    return Logged(path.stem, state, control, hz)


def samples(run: Logged, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Inputs (N, 6) = (roll, vx, vy, r, steering, throttle) and targets (N, 4) = d/dt of the first four."""
    stride = int(round(dt * run.hz))
    if stride < 1 or abs(stride / run.hz - dt) > 1e-6:
        raise ControlError(f"dt {dt} s is not a whole number of the logs' {run.hz:g} Hz samples")
    s, u = run.state[:, 3:7], run.control
    n = len(s) - stride
    mean_u = np.mean(np.stack([u[i : i + n] for i in range(stride)]), axis=0)
    x = np.concatenate([s[:n], mean_u], axis=1)
    y = (s[stride:] - s[:n]) / dt
    return x, y


def _train(x: np.ndarray, y: np.ndarray, seed: int, epochs: int, log: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    """Fit the tanh MLP on standardised data; return the layers (W (out, in), b) with the scaling folded in."""
    import torch

    torch.manual_seed(seed)
    mx, sx = x.mean(0), x.std(0) + 1e-6
    my, sy = y.mean(0), y.std(0) + 1e-6
    xt = torch.tensor((x - mx) / sx, dtype=torch.float32)
    yt = torch.tensor((y - my) / sy, dtype=torch.float32)
    widths = (6, *HIDDEN, 4)
    layers: list[torch.nn.Module] = []
    for i in range(len(widths) - 1):
        layers.append(torch.nn.Linear(widths[i], widths[i + 1]))
        if i < len(widths) - 2:
            layers.append(torch.nn.Tanh())
    net = torch.nn.Sequential(*layers)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs)
    gen = torch.Generator().manual_seed(seed)
    batch = 512
    for epoch in range(epochs):
        perm = torch.randperm(len(xt), generator=gen)
        total = 0.0
        for i in range(0, len(xt), batch):
            idx = perm[i : i + batch]
            loss = torch.nn.functional.mse_loss(net(xt[idx]), yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        if log is not None and (epoch % 10 == 0 or epoch == epochs - 1):
            log(f"epoch {epoch + 1}/{epochs}: standardised MSE {total / len(xt):.4f}")
    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    out = [(m.weight.detach().double().numpy().copy(), m.bias.detach().double().numpy().copy()) for m in linears]
    w1, b1 = out[0]
    out[0] = (w1 / sx[None, :], b1 - (w1 / sx[None, :]) @ mx)
    w3, b3 = out[-1]
    out[-1] = (w3 * sy[:, None], b3 * sy + my)
    return out


def _autorally_arrays(layers: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, np.ndarray]:
    """The layers in AutoRally's keys and sign conventions (heading rate and steering negated)."""
    arrays = {}
    for i, (w, b) in enumerate(layers, start=1):
        w, b = w.copy(), b.copy()
        if i == 1:
            w[:, 3] *= -1.0
            w[:, 4] *= -1.0
        if i == len(layers):
            w[3, :] *= -1.0
            b[3] *= -1.0
        arrays[f"dynamics_W{i}"] = w
        arrays[f"dynamics_b{i}"] = b
    return arrays


def evaluate_model(dynamics: Any, runs: list[Logged], dt: float, horizon_s: float = 1.5) -> dict[str, Any]:
    """One-step RMSE of the derivatives and the error after an open-loop ``horizon_s`` rollout (logged controls)."""
    import torch

    xs, ys = zip(*(samples(r, dt) for r in runs), strict=True)
    x, y = np.concatenate(xs), np.concatenate(ys)
    state = np.zeros((len(x), 7))
    state[:, 3:7] = x[:, :4]
    with torch.no_grad():
        pred = dynamics.step(torch.tensor(state, dtype=torch.float32), torch.tensor(x[:, 4:], dtype=torch.float32),
                             dt)
    deriv = (pred.double().numpy()[:, 3:7] - state[:, 3:7]) / dt
    rmse = np.sqrt(np.mean((deriv - y) ** 2, axis=0))
    steps = int(round(horizon_s / dt))
    pos_err, speed_err, yaw_err = [], [], []
    for r in runs:
        stride = int(round(dt * r.hz))
        sub_s, sub_u = r.state[::stride], r.control[::stride]
        starts = np.arange(0, len(sub_s) - steps - 1, max(int(round(0.5 / dt)), 1))
        if not len(starts):
            continue
        u = np.stack([sub_u[s : s + steps] for s in starts], axis=1)  # (T, K, 2)
        with torch.no_grad():
            roll = _rollout_many(dynamics, sub_s[starts], u, dt)
        end = np.stack([sub_s[s + steps] for s in starts])
        pos_err.append(np.hypot(roll[:, 0] - end[:, 0], roll[:, 1] - end[:, 1]))
        speed_err.append(np.abs(roll[:, 4] - end[:, 4]))
        yaw_err.append(np.abs(np.angle(np.exp(1j * (roll[:, 2] - end[:, 2])))))
    names = ("roll_rate", "vx_dot", "vy_dot", "yaw_accel")
    out: dict[str, Any] = {"samples": len(x), "one_step_rmse": {n: float(v) for n, v in zip(names, rmse, strict=True)},
                           "target_std": {n: float(v) for n, v in zip(names, y.std(0), strict=True)}}
    if pos_err:
        p, v, a = np.concatenate(pos_err), np.concatenate(speed_err), np.concatenate(yaw_err)
        out[f"rollout_{horizon_s:g}s"] = {"starts": len(p), "position_m_median": float(np.median(p)),
                                          "position_m_p90": float(np.percentile(p, 90)),
                                          "speed_mps_median": float(np.median(v)),
                                          "yaw_rad_median": float(np.median(a))}
    return out


def _rollout_many(dynamics: Any, starts: np.ndarray, controls: np.ndarray, dt: float) -> np.ndarray:
    """Final states (K, 7) of rollouts from different ``starts`` (K, 7) under ``controls`` (T, K, 2)."""
    import torch

    s = torch.tensor(starts, dtype=torch.float32)
    u = torch.tensor(controls, dtype=torch.float32)
    for t in range(u.shape[0]):
        s = dynamics.step(s, u[t], dt)
    return s.double().numpy()


def fit_dynamics(synth_out: Path, out: Path, *, dt: float = 0.02, epochs: int = 60, seed: int = 0,
                 log: Any = None) -> dict[str, Any]:
    """Fit the network from ``synth_out/truth/*.h5``, write ``out`` (npz) and ``out`` with .json; return the report."""
    from costmap_data.control.dynamics import AutoRallyNNDynamics, BicycleDynamics
    from costmap_data.control.models import mismatched_params
    from costmap_data.io import atomic_path, atomic_write_json

    files = sorted((Path(synth_out) / "truth").glob("*.h5"))
    if not files:
        raise InputError("no truth/*.h5 in the synth output", path=synth_out,
                         hint="pass the --out folder of `costmap-data synth`")
    runs = [read_logged(f) for f in files]
    if len(runs) > 1:
        train_runs, held = runs[:-1], runs[-1:]
    else:
        r = runs[0]
        cut = int(len(r.state) * 0.8)
        train_runs = [Logged(r.name, r.state[:cut], r.control[:cut], r.hz)]
        held = [Logged(r.name, r.state[cut:], r.control[cut:], r.hz)]
    xs, ys = zip(*(samples(r, dt) for r in train_runs), strict=True)
    started = time.perf_counter()
    layers = _train(np.concatenate(xs), np.concatenate(ys), seed, epochs, log)
    arrays = _autorally_arrays(layers)
    out = Path(out)
    with atomic_path(out) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, allow_pickle=False, **arrays)
    model = AutoRallyNNDynamics.from_npz(out)
    report = {
        "file": out.name, "structure": list(model.structure), "dt": dt, "epochs": epochs, "seed": seed,
        "train_runs": [r.name for r in train_runs], "held_out": [r.name for r in held],
        "fit_seconds": round(time.perf_counter() - started, 1),
        "command": f"costmap-data fit-dynamics {synth_out} --out {out.name} --epochs {epochs} --seed {seed}",
        "held_out_errors": {"nn": evaluate_model(model, held, dt),
                            "bicycle-mismatch (seed 0)": evaluate_model(BicycleDynamics(mismatched_params(0)[0]),
                                                                        held, dt),
                            "bicycle-nominal": evaluate_model(BicycleDynamics(), held, dt)},
    }
    atomic_write_json(out.with_suffix(".json"), report)
    return report


def summary_lines(report: dict[str, Any]) -> list[str]:
    """Human-readable lines of a fit report."""
    lines = []
    for name, e in report["held_out_errors"].items():
        one = ", ".join(f"{k} {v:.3g}" for k, v in e["one_step_rmse"].items())
        roll = e.get("rollout_1.5s")
        tail = (f"; 1.5 s rollout: position {roll['position_m_median']:.2f} m median "
                f"({roll['position_m_p90']:.2f} m p90), speed {roll['speed_mps_median']:.2f} m/s"
                if roll else "")
        lines.append(f"{name}: one-step RMSE {one}{tail}")
    return lines
