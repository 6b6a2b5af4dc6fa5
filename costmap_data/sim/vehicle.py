"""Dynamic bicycle model of the 1:5 scale AutoRally car, written once for numpy arrays and torch tensors.

State (AutoRally's order, :data:`STATE_NAMES`): ``x, y`` position of the centre of gravity in ``map`` (m), ``yaw``
heading in ``map`` (rad, ENU: 0 = +x, counter-clockwise positive), ``roll`` (rad, REP-103: positive = right side
down), ``vx, vy`` body-frame velocity of the centre of gravity (m/s, x forward, y left) and ``yaw_rate``
(rad/s, d yaw / dt, counter-clockwise positive). Controls (:data:`CONTROL_NAMES`): ``steering`` in [-1, 1]
(+ = steer left, the REP-103 sense; the wheel angle is ``steering * max_steer_rad``) and ``throttle`` in [-1, 1]
(positive drives the motor, negative brakes; the car never reverses). Note that AutoRally's own
``chassisCommand.steering`` has the opposite sign (its Gazebo controller sets the wheel angle to -25° x steering,
and its learned dynamics turn right for positive steering): convert at the boundary to AutoRally's formats.

Physics: front and rear axle lateral forces from a simplified Pacejka curve ``D sin(C atan(B alpha))`` with
``D = mu Fz`` reduced by the friction ellipse when the axle also transmits drive or brake force; a power-limited
motor and brakes split between the axles; aerodynamic drag and rolling resistance; a first-order roll state driven
by the lateral acceleration (roll does not feed back into the planar motion). Below ``low_speed`` the tyre forces
fade out and the lateral states relax towards the kinematic bicycle, so the model is well defined at standstill.

Integration (:func:`step`): the lateral subsystem (vy, yaw_rate) is stiff at low speed (its eigenvalues reach
several hundred per second), so it is advanced by a linearly implicit Euler step with the tyre forces written as
secant stiffness times slip angle; speed explicitly, roll exactly for the frozen lateral acceleration, pose with the
updated velocities at the mid-step heading. The step is stable for any dt used here (0.005 s in the simulator,
0.02 s in MPPI) and converges to :func:`derivatives` as dt -> 0.

Every function works on numpy arrays and torch tensors of shape ``(..., 7)`` / ``(..., 2)`` (batched over the
leading dimensions) and returns the same kind; only ``+ - * /`` and functions from the matching namespace are used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

STATE_NAMES = ("x", "y", "yaw", "roll", "vx", "vy", "yaw_rate")
CONTROL_NAMES = ("steering", "throttle")
STATE_DIM = len(STATE_NAMES)
CONTROL_DIM = len(CONTROL_NAMES)
GRAVITY = 9.81


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the 1:5 scale car (SI units). Defaults approximate the AutoRally platform."""

    mass: float = 21.88
    """Total mass (kg)."""
    iz: float = 1.124
    """Yaw moment of inertia about the centre of gravity (kg m²)."""
    lf: float = 0.34
    """Distance from the centre of gravity to the front axle (m)."""
    lr: float = 0.23
    """Distance from the centre of gravity to the rear axle (m)."""
    cg_height: float = 0.12
    """Height of the centre of gravity above the roll axis / ground (m); drives the roll moment."""
    wheel_radius: float = 0.095
    """Tyre rolling radius (m); wheel speed = vx / wheel_radius."""
    max_steer_rad: float = 0.40
    """Front wheel angle at steering = ±1 (rad)."""
    mu: float = 0.70
    """Tyre-ground friction coefficient (dirt); sets the cornering limit ≈ mu·g ≈ 6.9 m/s²."""
    tyre_b: float = 10.0
    """Pacejka stiffness factor B (1/rad); the cornering stiffness per unit load is B·C·mu."""
    tyre_c: float = 1.4
    """Pacejka shape factor C; the peak force is at alpha = tan(pi / (2 C)) / B (≈ 0.2 rad)."""
    motor_force: float = 120.0
    """Largest tractive force at full throttle, at low speed (N)."""
    motor_power: float = 600.0
    """Largest tractive power at full throttle (W); the force is min(motor_force, power / speed)."""
    brake_force: float = 160.0
    """Braking force at throttle = -1 (N), opposing the motion."""
    front_force_share: float = 0.5
    """Share of drive and brake force on the front axle (0.5: four-wheel drive with an even split)."""
    drag_coeff: float = 0.5
    """Aerodynamic drag: force = drag_coeff · vx · |vx| (N s²/m²)."""
    rolling_coeff: float = 0.04
    """Rolling resistance as a fraction of the weight (dimensionless)."""
    roll_stiffness: float = 400.0
    """Roll stiffness of the suspension (N m / rad)."""
    roll_damping: float = 40.0
    """Roll damping (N m s / rad); roll time constant = roll_damping / roll_stiffness."""
    low_speed: float = 0.5
    """Below this speed (m/s) tyre forces fade out and the kinematic bicycle takes over."""
    kinematic_tau: float = 0.1
    """Relaxation time of vy and yaw rate towards the kinematic bicycle at low speed (s)."""
    stop_speed: float = 0.2
    """Speed scale (m/s) over which brake and rolling forces fade in (tanh) so the car stops without chatter."""

    @property
    def wheelbase(self) -> float:
        """lf + lr (m)."""
        return self.lf + self.lr

    @property
    def front_load(self) -> float:
        """Static normal force on the front axle (N)."""
        return self.mass * GRAVITY * self.lr / self.wheelbase

    @property
    def rear_load(self) -> float:
        """Static normal force on the rear axle (N)."""
        return self.mass * GRAVITY * self.lf / self.wheelbase


class _Ops:
    """The handful of array functions the model needs, taken from numpy or torch according to the input."""

    def __init__(self, like: Any) -> None:
        self.torch = type(like).__module__.startswith("torch")
        if self.torch:
            import torch

            self.lib: Any = torch
        else:
            self.lib = np

    def clip(self, x: Any, lo: float, hi: float) -> Any:
        return self.lib.clamp(x, lo, hi) if self.torch else np.clip(x, lo, hi)

    def maximum(self, x: Any, lo: float) -> Any:
        return self.lib.clamp(x, min=lo) if self.torch else np.maximum(x, lo)

    def stack(self, parts: list[Any]) -> Any:
        return self.lib.stack(parts, dim=-1) if self.torch else np.stack(parts, axis=-1)

    def __getattr__(self, name: str) -> Any:  # sin, cos, atan, tanh, sqrt, exp, abs, where
        if name == "atan":
            return self.lib.atan if self.torch else np.arctan
        return getattr(self.lib, name)


def _as_array(x: Any) -> Any:
    return x if type(x).__module__.startswith("torch") else np.asarray(x, dtype=np.float64)


def _tyre(alpha: Any, peak: Any, p: VehicleParams, ops: _Ops) -> tuple[Any, Any]:
    """Lateral axle force and its secant stiffness ``force / alpha`` (> 0) for slip angle ``alpha`` (rad)."""
    tiny = 1e-6
    alpha_s = ops.where(ops.abs(alpha) < tiny, tiny, alpha)
    force_s = peak * ops.sin(p.tyre_c * ops.atan(p.tyre_b * alpha_s))
    secant = force_s / alpha_s
    return secant * alpha, secant


def _terms(state: Any, control: Any, p: VehicleParams, ops: _Ops) -> dict[str, Any]:
    """Forces and the linear-in-(vy, yaw_rate) form of the lateral dynamics at one state."""
    yaw, vx, vy, r = state[..., 2], state[..., 4], state[..., 5], state[..., 6]
    steer = ops.clip(control[..., 0], -1.0, 1.0)
    throttle = ops.clip(control[..., 1], -1.0, 1.0)
    delta = p.max_steer_rad * steer
    cos_d, sin_d = ops.cos(delta), ops.sin(delta)

    # Longitudinal: power-limited motor, brakes opposing the motion, split over the axles, traction-limited.
    abs_vx = ops.abs(vx)
    drive = ops.maximum(throttle, 0.0) * (p.motor_power / ops.maximum(abs_vx, p.motor_power / p.motor_force))
    fade = ops.tanh(vx / p.stop_speed)
    brake = ops.maximum(-throttle, 0.0) * p.brake_force * fade
    fx = drive - brake
    grip_f, grip_r = p.mu * p.front_load, p.mu * p.rear_load
    fxf = ops.clip(p.front_force_share * fx, -0.98 * grip_f, 0.98 * grip_f)
    fxr = ops.clip((1.0 - p.front_force_share) * fx, -0.98 * grip_r, 0.98 * grip_r)

    # Lateral: friction ellipse, slip angles with a floored speed, forces faded out below low_speed.
    speed = ops.maximum(vx, p.low_speed)
    grip = ops.clip(vx / p.low_speed, 0.0, 1.0)
    peak_f = grip * ops.sqrt(grip_f * grip_f - fxf * fxf)
    peak_r = grip * ops.sqrt(grip_r * grip_r - fxr * fxr)
    alpha_f = delta - (vy + p.lf * r) / speed
    alpha_r = -(vy - p.lr * r) / speed
    fyf, cf = _tyre(alpha_f, peak_f, p, ops)
    fyr, cr = _tyre(alpha_r, peak_r, p, ops)

    drag = p.drag_coeff * vx * abs_vx + p.rolling_coeff * p.mass * GRAVITY * fade
    force_x = fxr + fxf * cos_d - fyf * sin_d - drag
    force_y = fyr + fyf * cos_d + fxf * sin_d

    # Kinematic relaxation at low speed: targets yaw_rate = vx tan(delta) / L, vy = lr * yaw_rate.
    kin = (1.0 - grip) / p.kinematic_tau
    r_kin = vx * ops.tan(delta) / p.wheelbase
    vy_kin = p.lr * r_kin

    # d/dt (vy, r) = A @ (vy, r) + b  with the secant stiffnesses frozen.
    cfc = cf * cos_d
    a11 = -(cfc + cr) / (p.mass * speed) - kin
    a12 = (-cfc * p.lf + cr * p.lr) / (p.mass * speed) - vx
    a21 = (-p.lf * cfc + p.lr * cr) / (p.iz * speed)
    a22 = -(p.lf * p.lf * cfc + p.lr * p.lr * cr) / (p.iz * speed) - kin
    b1 = (cfc * delta + fxf * sin_d) / p.mass + kin * vy_kin
    b2 = p.lf * (cfc * delta + fxf * sin_d) / p.iz + kin * r_kin
    return {
        "yaw": yaw, "vx": vx, "vy": vy, "r": r, "delta": delta,
        "force_x": force_x, "force_y": force_y, "fyf": fyf, "fxf": fxf, "fyr": fyr, "cos_d": cos_d, "sin_d": sin_d,
        "kin": kin, "r_kin": r_kin, "vy_kin": vy_kin,
        "a11": a11, "a12": a12, "a21": a21, "a22": a22, "b1": b1, "b2": b2,
    }


def _roll_rate(roll: Any, ay: Any, p: VehicleParams) -> Any:
    return (p.mass * ay * p.cg_height - p.roll_stiffness * roll) / p.roll_damping


def derivatives(state: Any, control: Any, params: VehicleParams | None = None) -> Any:
    """Time derivative of ``state`` (..., 7) under ``control`` (..., 2); same array kind and shape as ``state``."""
    p = params or VehicleParams()
    state, control = _as_array(state), _as_array(control)
    ops = _Ops(state)
    t = _terms(state, control, p, ops)
    yaw, vx, vy, r = t["yaw"], t["vx"], t["vy"], t["r"]
    vx_dot = t["force_x"] / p.mass + vy * r
    vy_dot = t["a11"] * vy + t["a12"] * r + t["b1"]
    r_dot = t["a21"] * vy + t["a22"] * r + t["b2"]
    ay = vy_dot + vx * r
    cos_y, sin_y = ops.cos(yaw), ops.sin(yaw)
    return ops.stack([
        vx * cos_y - vy * sin_y,
        vx * sin_y + vy * cos_y,
        r,
        _roll_rate(state[..., 3], ay, p),
        vx_dot,
        vy_dot,
        r_dot,
    ])


def body_acceleration(state: Any, control: Any, params: VehicleParams | None = None) -> tuple[Any, Any]:
    """Acceleration of the centre of gravity in ``base_link`` axes (ax forward, ay left; m/s², no gravity).

    The IMU's specific force is this plus gravity rotated into the body. Shapes ``(...,)`` each.
    """
    p = params or VehicleParams()
    state, control = _as_array(state), _as_array(control)
    d = derivatives(state, control, p)
    vx, vy, r = state[..., 4], state[..., 5], state[..., 6]
    return d[..., 4] - vy * r, d[..., 5] + vx * r


def step(state: Any, control: Any, params: VehicleParams | None = None, dt: float = 0.005) -> Any:
    """Advance ``state`` (..., 7) by ``dt`` seconds under a constant ``control`` (..., 2) (see module docstring)."""
    p = params or VehicleParams()
    state, control = _as_array(state), _as_array(control)
    ops = _Ops(state)
    t = _terms(state, control, p, ops)
    yaw, vx, vy, r = t["yaw"], t["vx"], t["vy"], t["r"]

    vx_new = vx + dt * (t["force_x"] / p.mass + vy * r)

    # Linearly implicit Euler on (vy, r): (I - dt A) z_new = z + dt b, solved by Cramer's rule.
    m11 = 1.0 - dt * t["a11"]
    m12 = -dt * t["a12"]
    m21 = -dt * t["a21"]
    m22 = 1.0 - dt * t["a22"]
    rhs1 = vy + dt * t["b1"]
    rhs2 = r + dt * t["b2"]
    det = ops.maximum(m11 * m22 - m12 * m21, 0.05)
    vy_new = (m22 * rhs1 - m12 * rhs2) / det
    r_new = (m11 * rhs2 - m21 * rhs1) / det

    # Roll: exact first-order response to the lateral acceleration of this step.
    ay = (vy_new - vy) / dt + vx * r_new
    roll_ss = p.mass * ay * p.cg_height / p.roll_stiffness
    decay = math.exp(-dt * p.roll_stiffness / p.roll_damping)
    roll_new = roll_ss + (state[..., 3] - roll_ss) * decay

    yaw_mid = yaw + 0.5 * dt * r_new
    cos_y, sin_y = ops.cos(yaw_mid), ops.sin(yaw_mid)
    return ops.stack([
        state[..., 0] + dt * (vx_new * cos_y - vy_new * sin_y),
        state[..., 1] + dt * (vx_new * sin_y + vy_new * cos_y),
        yaw + dt * r_new,
        roll_new,
        vx_new,
        vy_new,
        r_new,
    ])


def simulate(
    state: np.ndarray, controls: np.ndarray, params: VehicleParams | None = None, dt: float = 0.005
) -> np.ndarray:
    """Roll ``state`` (7,) through ``controls`` (N, 2) held for ``dt`` each; returns the states (N + 1, 7)."""
    out = np.empty((len(controls) + 1, STATE_DIM))
    out[0] = state
    for i, u in enumerate(controls):
        out[i + 1] = step(out[i], u, params, dt)
    return out
