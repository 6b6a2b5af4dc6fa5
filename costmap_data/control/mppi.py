"""Model predictive path integral control (Williams et al.; paper eq. 1-2), vectorised over rollouts in torch.

One :meth:`MPPI.command`:

1. sample ``K`` control sequences around the plan ``U`` (T, 2): ``V_k = clamp(U + eps_k)`` with
   ``eps ~ N(0, diag(steering_std, throttle_std)^2)``; rollout 0 is the plan itself (no noise) and the last
   ``zero_mean_fraction`` of the rollouts are sampled around zero, as AutoRally does;
2. roll every sequence through the dynamics from the current state (T steps of ``dt``);
3. cost every rollout, ``S_k = reduce_t q(x_t) + gamma * reduce_t U_t' Sigma^-1 eps_t`` (see :mod:`costs`);
4. weight ``w_k = exp(-(S_k - min S) / lambda) / eta`` and set ``U = sum_k w_k V_k`` (the exponentially
   weighted average of eq. 2, computed on the clamped sequences the rollouts actually used);
5. optionally smooth ``U`` with AutoRally's Savitzky-Golay filter (taps -3, 12, 17, 12, -3 over 35, with the two
   previously executed controls before the plan), return ``U_0`` and shift the plan by one step (warm start),
   appending ``(init_steering, init_throttle)``.

Tensors are float32 on ``device``; states are in the frame of the cost map sampler (``map`` for a survey map,
any consistent odometry frame for a body-frame network map).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch

from costmap_data.control.config import MPPIConfig, ShiftFill
from costmap_data.control.costs import CostMapSampler, RolloutCosts, rollout_costs
from costmap_data.control.dynamics import Dynamics, _step_loop
from costmap_data.errors import ControlError
from costmap_data.sim.vehicle import CONTROL_DIM, STATE_DIM

SAVITZKY_GOLAY = (-3.0 / 35.0, 12.0 / 35.0, 17.0 / 35.0, 12.0 / 35.0, -3.0 / 35.0)


@contextmanager
def _cpu_threads(threads: int | None) -> Iterator[None]:
    """Run the block with ``threads`` torch intra-op threads, restoring the previous count afterwards."""
    if threads is None or threads == torch.get_num_threads():
        yield
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


class MPPI:
    """Sampling-based MPC around a warm-started plan; see the module docstring for one iteration."""

    def __init__(self, config: MPPIConfig | None = None, dynamics: Dynamics | None = None,
                 device: torch.device | str = "cpu") -> None:
        from costmap_data.control.dynamics import BicycleDynamics

        self.cfg = cfg = config or MPPIConfig()
        self.device = torch.device(device)
        self.dynamics = (dynamics or BicycleDynamics(compile=cfg.compile)).to(self.device)
        k, t = cfg.rollouts, cfg.horizon
        dev, f32 = self.device, torch.float32
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(cfg.seed)
        self.std = torch.tensor([cfg.steering_std, cfg.throttle_std], device=dev, dtype=f32)
        self.low = torch.tensor([cfg.steering_min, cfg.throttle_min], device=dev, dtype=f32)
        self.high = torch.tensor([cfg.steering_max, cfg.throttle_max], device=dev, dtype=f32)
        init = torch.tensor([cfg.init_steering, cfg.init_throttle], device=dev, dtype=f32)
        self.init_u = init.clamp(self.low, self.high)
        self.zero_mean = int(cfg.zero_mean_fraction * k)
        self._threads = cfg.threads if self.device.type == "cpu" else None
        # Noise and controls are stored component-major, (2, T, K), and handed out as (T, K, 2) views: the
        # dynamics and the costs read contiguous (T, K) slabs per control.
        self._noise_cm = torch.empty((CONTROL_DIM, t, k), device=dev, dtype=f32)
        self._controls_cm = torch.empty((CONTROL_DIM, t, k), device=dev, dtype=f32)
        self._noise = self._noise_cm.permute(1, 2, 0)
        self._controls = self._controls_cm.permute(1, 2, 0)
        self._std_cm = self.std.view(CONTROL_DIM, 1, 1)
        self._low_cm = self.low.view(CONTROL_DIM, 1, 1)
        self._high_cm = self.high.view(CONTROL_DIM, 1, 1)
        self.plan = torch.empty((t, CONTROL_DIM), device=dev, dtype=f32)
        self.history = torch.empty((2, CONTROL_DIM), device=dev, dtype=f32)
        self.last_costs: RolloutCosts | None = None
        self.last_weights: torch.Tensor | None = None
        self.reset()

    # --- lifecycle ------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the plan: every step back to ``(init_steering, init_throttle)``."""
        self.plan[:] = self.init_u
        self.history[:] = self.init_u
        self.last_costs = None
        self.last_weights = None

    # --- the steps of one iteration (public so they can be tested one by one) ---------------------------------
    def sample(self, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Control sequences ``V`` (T, K, 2) around the plan. ``noise``: standard normal (T, K, 2) to use."""
        eps = self._noise_cm
        if noise is None:
            torch.randn(eps.shape, generator=self.generator, out=eps)
        else:
            if tuple(noise.shape) != tuple(self._noise.shape):
                raise ControlError(f"noise must have shape {tuple(self._noise.shape)}, got {tuple(noise.shape)}")
            self._noise.copy_(noise)
        eps.mul_(self._std_cm)
        v = self._controls_cm
        plan_cm = self.plan.t()  # (2, T)
        torch.add(eps, plan_cm[:, :, None], out=v)
        v[:, :, 0] = plan_cm  # the nominal rollout
        if self.zero_mean:
            v[:, :, -self.zero_mean :] = eps[:, :, -self.zero_mean :]
        torch.clamp(v, self._low_cm, self._high_cm, out=v)
        return self._controls

    def rollout(self, state: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        """States (T, K, 7) after each step of ``controls`` (T, K, 2) from ``state`` (7,)."""
        fast = getattr(self.dynamics, "rollout", None)
        with _cpu_threads(self._threads):
            if fast is not None:
                return fast(state, controls, self.cfg.dt)
            return _step_loop(self.dynamics, state, controls, self.cfg.dt)

    def evaluate(self, states: torch.Tensor, controls: torch.Tensor, cost_map: CostMapSampler) -> RolloutCosts:
        """Cost terms of every rollout (see :mod:`costmap_data.control.costs`)."""
        with _cpu_threads(self._threads):
            return rollout_costs(states, controls, self.plan, self.std, cost_map, self.cfg)

    def weights(self, total: torch.Tensor) -> torch.Tensor:
        """Normalised importance weights (K,): exp(-(S - min S) / lambda) / eta."""
        w = torch.exp(-(total - total.min()) / self.cfg.temperature)
        return w / w.sum()

    def update(self, weights: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        """New plan (T, 2) = sum_k w_k V_k; stored as :attr:`plan` and returned."""
        cm = controls.permute(2, 0, 1)  # (2, T, K): contiguous when the controls come from sample()
        if not cm.is_contiguous():
            cm = cm.contiguous()
        self.plan.copy_(torch.mv(cm.view(-1, cm.shape[-1]), weights.to(cm.dtype)).view(CONTROL_DIM, -1).t())
        return self.plan

    def smooth(self) -> None:
        """AutoRally's Savitzky-Golay smoothing of the plan, preceded by the two executed controls.

        The filter's negative taps can overshoot a plan that sits at a limit, so the result is clamped again.
        """
        last = self.plan[-1:].expand(2, CONTROL_DIM)
        padded = torch.cat([self.history, self.plan, last], dim=0)  # (T + 4, 2)
        t = self.plan.shape[0]
        out = torch.zeros_like(self.plan)
        for i, c in enumerate(SAVITZKY_GOLAY):
            out.add_(padded[i : i + t], alpha=c)
        torch.clamp(out, self.low, self.high, out=self.plan)

    # --- the controller -------------------------------------------------------------------------------------
    def _state_tensor(self, state: Any) -> torch.Tensor:
        s = torch.as_tensor(np.asarray(state, dtype=np.float32) if not isinstance(state, torch.Tensor) else state)
        s = s.to(device=self.device, dtype=torch.float32).reshape(-1)
        if s.shape != (STATE_DIM,):
            raise ControlError(f"MPPI state must have {STATE_DIM} values (x, y, yaw, roll, vx, vy, yaw_rate), "
                               f"got shape {tuple(s.shape)}")
        if not torch.isfinite(s).all():
            raise ControlError(f"MPPI state is not finite: {s.tolist()}")
        return s

    @torch.no_grad()
    def optimise(self, state: Any, cost_map: CostMapSampler, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Run ``iterations`` MPPI updates of the plan from ``state`` without executing anything; returns the plan."""
        s = self._state_tensor(state)
        with _cpu_threads(self._threads):
            for _ in range(self.cfg.iterations):
                controls = self.sample(noise)
                states = self.rollout(s, controls)
                self.last_costs = self.evaluate(states, controls, cost_map)
                self.last_weights = self.weights(self.last_costs.total)
                self.update(self.last_weights, controls)
        return self.plan

    @torch.no_grad()
    def command(self, state: Any, cost_map: CostMapSampler, noise: torch.Tensor | None = None) -> np.ndarray:
        """Optimise from ``state`` (7,) on ``cost_map`` and return the control to apply now, (2,) float64.

        The plan is then shifted by one step (warm start for the next call, ``dt`` later).
        """
        self.optimise(state, cost_map, noise)
        if self.cfg.smooth:
            self.smooth()
        u0 = self.plan[0].clone()
        self.history[0] = self.history[1]
        self.history[1] = u0
        self.plan[:-1] = self.plan[1:].clone()
        if self.cfg.shift_fill is ShiftFill.init:
            self.plan[-1] = self.init_u
        return u0.cpu().numpy().astype(np.float64)

    @torch.no_grad()
    def planned_trajectory(self, state: Any) -> np.ndarray:
        """States (T + 1, 7) of the current plan rolled out from ``state`` (for plots and diagnostics)."""
        s = self._state_tensor(state)
        states = self.rollout(s, self.plan[:, None, :].clone())[:, 0]
        return torch.cat([s[None], states], dim=0).cpu().numpy().astype(np.float64)
