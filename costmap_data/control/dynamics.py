"""Dynamics models MPPI rolls out: the simulator's bicycle model and AutoRally's neural network, in torch.

Both use the project's state convention (:mod:`costmap_data.sim.vehicle`): ``(x, y, yaw, roll, vx, vy,
yaw_rate)`` with ENU yaw and ``yaw_rate = d yaw / dt``, controls ``(steering, throttle)`` with steering + = left.

AutoRally's network file (``autorally_nnet_09_12_2018.npz``) is a 6-32-32-4 tanh MLP ``dynamics_W1`` (32, 6),
``dynamics_b1`` (32,), ``dynamics_W2`` (32, 32), ``dynamics_b2`` (32,), ``dynamics_W3`` (4, 32), ``dynamics_b3``
(4,), inputs ``(roll, vx, vy, heading_rate, steering, throttle)``, outputs their time derivatives. AutoRally's
kinematics integrate ``yaw' = -heading_rate`` ("pose estimate actually gives the negative yaw derivative") and its
network turns right for positive steering, so its heading rate and steering are the negatives of ours; the loader
folds those two sign flips into the first and last layers, so rollouts here are in the project's convention.
Integration is AutoRally's explicit Euler step ``s += ds/dt * dt``.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from costmap_data.errors import ControlError
from costmap_data.sim.vehicle import CONTROL_DIM, STATE_DIM, VehicleParams
from costmap_data.sim.vehicle import step as vehicle_step

NN_KEYS = {
    "dynamics_W1": (32, 6),
    "dynamics_b1": (32,),
    "dynamics_W2": (32, 32),
    "dynamics_b2": (32,),
    "dynamics_W3": (4, 32),
    "dynamics_b3": (4,),
}
"""Expected keys and shapes of AutoRally's 6-32-32-4 network file (hidden widths may differ; see from_npz)."""


class Dynamics(Protocol):
    """A batched discrete-time model: ``step(state (K, 7), control (K, 2), dt) -> state (K, 7)``."""

    def step(self, state: torch.Tensor, control: torch.Tensor, dt: float) -> torch.Tensor: ...

    def to(self, device: torch.device | str) -> Dynamics: ...


class BicycleDynamics:
    """The simulator's dynamic bicycle (:func:`costmap_data.sim.vehicle.step`) on torch tensors."""

    def __init__(self, params: VehicleParams | None = None, compile: bool = False) -> None:
        self.params = params or VehicleParams()
        self._fn: Any = self._step
        self.compiled = compile
        if compile:
            self._fn = torch.compile(self._step, dynamic=False, fullgraph=True)

    def _step(self, state: torch.Tensor, control: torch.Tensor, dt: float) -> torch.Tensor:
        return vehicle_step(state, control, self.params, dt)

    def step(self, state: torch.Tensor, control: torch.Tensor, dt: float) -> torch.Tensor:
        if not self.compiled:
            return self._fn(state, control, dt)
        try:
            return self._fn(state, control, dt)
        except torch._dynamo.exc.TorchDynamoException as err:  # e.g. no C++ compiler: run eagerly instead
            warnings.warn(f"torch.compile of the bicycle dynamics failed, running eagerly: {err}", stacklevel=2)
            self._fn, self.compiled = self._step, False
            return self._fn(state, control, dt)

    def to(self, device: torch.device | str) -> BicycleDynamics:
        return self  # parameters are Python floats

    def rollout(self, state: torch.Tensor, controls: torch.Tensor, dt: float) -> torch.Tensor:
        """States (T, K, 7) after each of ``controls`` (T, K, 2) from ``state`` (7,), as a view of a component-major
        (7, T, K) tensor. On the CPU (and not compiled) this is the hand-vectorised numpy step of
        :mod:`costmap_data.control.fast_bicycle`; elsewhere T calls of :meth:`step`."""
        if controls.device.type != "cpu" or self.compiled or controls.dtype != torch.float32:
            return _step_loop(self, state, controls, dt)
        from costmap_data.control.fast_bicycle import rollout_bicycle

        u = controls.permute(2, 0, 1).contiguous().numpy()  # free when the controls are component-major already
        out = rollout_bicycle(state.detach().cpu().numpy(), u, self.params, dt)
        return torch.from_numpy(out).permute(1, 2, 0)


class AutoRallyNNDynamics:
    """AutoRally's learned dynamics network (see the module docstring for the file format and conventions)."""

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray], source: str = "<arrays>") -> None:
        self.source = source
        w = [np.array(a, dtype=np.float64) for a in weights]
        b = [np.array(a, dtype=np.float64) for a in biases]
        # Fold AutoRally's sign conventions into the network: inputs 3 (heading rate) and 4 (steering) and
        # output 3 (d heading rate / dt) change sign.
        w[0][:, 3] *= -1.0
        w[0][:, 4] *= -1.0
        w[-1][3, :] *= -1.0
        b[-1][3] *= -1.0
        self._w64, self._b64 = w, b
        self._aug: list[torch.Tensor] = []
        self._aug_key: tuple[torch.device, torch.dtype] | None = None
        self.device = torch.device("cpu")
        self._load(torch.float32)

    def _load(self, dtype: torch.dtype) -> None:
        self.weights_t = [torch.tensor(a.T.copy(), dtype=dtype, device=self.device) for a in self._w64]  # (in, out)
        self.biases_t = [torch.tensor(a, dtype=dtype, device=self.device) for a in self._b64]

    @classmethod
    def from_npz(cls, path: Path | str) -> AutoRallyNNDynamics:
        """Load AutoRally's ``dynamics_W{i}`` / ``dynamics_b{i}`` file, checking every key and shape."""
        path = Path(path)
        if not path.is_file():
            raise ControlError("dynamics network file not found", path=path,
                               hint="pass AutoRally's autorally_nnet_*.npz or use the bicycle dynamics")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: np.asarray(data[k]) for k in data.files}
        except (OSError, ValueError) as err:
            raise ControlError(f"cannot read dynamics network file as .npz: {err}", path=path) from err
        layers = 1
        while f"dynamics_W{layers}" in arrays:
            layers += 1
        layers -= 1
        if layers < 1:
            raise ControlError(f"no dynamics_W1 in the file (keys: {sorted(arrays)})", path=path,
                               hint="expected AutoRally's keys dynamics_W1..W3 and dynamics_b1..b3")
        weights, biases = [], []
        width = 6
        for i in range(1, layers + 1):
            for key in (f"dynamics_W{i}", f"dynamics_b{i}"):
                if key not in arrays:
                    raise ControlError(f"missing key {key!r} (keys: {sorted(arrays)})", path=path)
            w, b = arrays[f"dynamics_W{i}"], arrays[f"dynamics_b{i}"]
            out = 4 if i == layers else (w.shape[0] if w.ndim == 2 else -1)
            if w.ndim != 2 or w.shape != (out, width):
                raise ControlError(
                    f"dynamics_W{i} has shape {w.shape}, expected ({out}, {width}) for a 6-...-4 network "
                    "with inputs (roll, vx, vy, heading rate, steering, throttle)", path=path)
            if b.shape != (out,):
                raise ControlError(f"dynamics_b{i} has shape {b.shape}, expected ({out},)", path=path)
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                raise ControlError(f"dynamics_W{i}/b{i} hold non-finite values", path=path)
            weights.append(w)
            biases.append(b)
            width = out
        return cls(weights, biases, source=str(path))

    @property
    def structure(self) -> tuple[int, ...]:
        """Layer widths, e.g. (6, 32, 32, 4)."""
        return (self._w64[0].shape[1], *(w.shape[0] for w in self._w64))

    def to(self, device: torch.device | str) -> AutoRallyNNDynamics:
        self.device = torch.device(device)
        self._load(torch.float32)
        return self

    def derivatives(self, state: torch.Tensor, control: torch.Tensor) -> torch.Tensor:
        """d/dt of (roll, vx, vy, yaw_rate) (K, 4) in the project's convention."""
        h = torch.cat([state[:, 3:7], control], dim=1)
        last = len(self.weights_t) - 1
        for i, (w, b) in enumerate(zip(self.weights_t, self.biases_t, strict=True)):
            h = torch.addmm(b, h, w)
            if i < last:
                h = torch.tanh(h)
        return h

    def step(self, state: torch.Tensor, control: torch.Tensor, dt: float) -> torch.Tensor:
        if state.shape[-1] != STATE_DIM or control.shape[-1] != CONTROL_DIM:
            raise ControlError(f"state/control must be (K, {STATE_DIM}) / (K, {CONTROL_DIM}), "
                               f"got {tuple(state.shape)} / {tuple(control.shape)}")
        dyn = self.derivatives(state, control)
        yaw, vx, vy = state[:, 2], state[:, 4], state[:, 5]
        cos_y, sin_y = torch.cos(yaw), torch.sin(yaw)
        kin = torch.stack([vx * cos_y - vy * sin_y, vx * sin_y + vy * cos_y, state[:, 6]], dim=1)
        return state + dt * torch.cat([kin, dyn], dim=1)

    def rollout(self, state: torch.Tensor, controls: torch.Tensor, dt: float) -> torch.Tensor:
        """States (T, K, 7) after each of ``controls`` (T, K, 2) from ``state`` (7,); same result as T ``step``s.

        Faster than stepping (BENCHMARKS.md, mppi): the network runs transposed, ``(width, K)`` activations, as
        three plain matrix products per step on preallocated buffers; the biases ride on a constant input row
        and on one extra hidden unit whose activation is always tanh(1) (``_augmented``), so no bias add and no
        concatenation is left in the loop. The result is a (T, K, 7) view of a contiguous (7, T, K) tensor,
        the layout the batched cost evaluation reads.
        """
        t_steps, k = controls.shape[:2]
        dev, dtype = controls.device, controls.dtype
        mats = self._augmented(dev, dtype)
        u = controls.permute(2, 0, 1)  # (2, T, K)
        out = torch.empty((STATE_DIM, t_steps, k), device=dev, dtype=dtype)
        inp = torch.empty((7, k), device=dev, dtype=dtype)  # roll, vx, vy, r, steering, throttle, 1
        inp[6] = 1.0
        inp[0:4] = state[3:7].to(dtype).reshape(4, 1)
        hidden = [torch.empty((m.shape[0], k), device=dev, dtype=dtype) for m in mats]
        last = len(mats) - 1
        for t in range(t_steps):
            inp[4:6].copy_(u[:, t])
            h = inp
            for i, m in enumerate(mats):
                h = torch.mm(m, h, out=hidden[i])
                if i < last:
                    h.tanh_()
            torch.add(inp[0:4], h, alpha=dt, out=out[3:7, t])
            inp[0:4].copy_(out[3:7, t])
        # The pose does not feed back into the network: integrate it for all steps at once afterwards.
        # Euler, as step(): pose_{t+1} = pose_t + dt * f(pose_t, d_t), with d_t the velocities before step t.
        d_before = torch.cat([state[3:7].to(dtype).reshape(4, 1, 1).expand(4, 1, k), out[3:7, :-1]], dim=1)
        vx, vy, r = d_before[1], d_before[2], d_before[3]
        yaw = torch.cumsum(r, 0).mul_(dt).add_(float(state[2]))  # yaw after each step
        yaw_before = torch.cat([torch.full((1, k), float(state[2]), device=dev, dtype=dtype), yaw[:-1]], dim=0)
        cy, sy = torch.cos(yaw_before), torch.sin(yaw_before)
        out[0] = torch.cumsum(vx * cy - vy * sy, 0).mul_(dt).add_(float(state[0]))
        out[1] = torch.cumsum(vx * sy + vy * cy, 0).mul_(dt).add_(float(state[1]))
        out[2] = yaw
        return out.permute(1, 2, 0)

    def _augmented(self, device: torch.device, dtype: torch.dtype) -> list[torch.Tensor]:
        """The layers as (out + 1, in + 1) matrices (the last (4, in + 1)) acting on column vectors.

        Layer 1's bias is its last column, multiplied by the constant input 1; its extra output unit has
        pre-activation 1, so after tanh it holds tanh(1), and each later layer's bias is its last column divided by
        tanh(1) (its own extra unit again has pre-activation tanh(1) / tanh(1) = 1).
        """
        key = (device, dtype)
        if self._aug_key != key:
            th1 = math.tanh(1.0)
            mats = []
            for i, (w, b) in enumerate(zip(self._w64, self._b64, strict=True)):
                last = i == len(self._w64) - 1
                a = np.zeros((w.shape[0] + (0 if last else 1), w.shape[1] + 1))
                a[: w.shape[0], : w.shape[1]] = w
                a[: w.shape[0], -1] = b if i == 0 else b / th1
                if not last:
                    a[-1, -1] = 1.0 if i == 0 else 1.0 / th1
                mats.append(torch.tensor(a, dtype=dtype, device=device))
            self._aug, self._aug_key = mats, key
        return self._aug


def _step_loop(dynamics: Any, state: torch.Tensor, controls: torch.Tensor, dt: float) -> torch.Tensor:
    """States (T, K, 7) from T calls of ``dynamics.step`` (the generic rollout), as a view of a component-major
    (7, T, K) tensor like :meth:`AutoRallyNNDynamics.rollout`."""
    t_steps, k = controls.shape[:2]
    out = torch.empty((STATE_DIM, t_steps, k), device=controls.device, dtype=controls.dtype)
    s = state.expand(k, STATE_DIM).contiguous()
    for t in range(t_steps):
        s = dynamics.step(s, controls[t], dt)
        out[:, t] = s.t()
    return out.permute(1, 2, 0)
