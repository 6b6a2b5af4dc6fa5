"""The simulator's dynamic bicycle step (:func:`costmap_data.sim.vehicle.step`) hand-vectorised for MPPI rollouts.

Same equations as ``sim.vehicle.step``, rearranged for speed on a CPU, where a rollout of K = 1920 states is
bound by the per-operation overhead (~1.4 us per torch op, ~0.5 us per numpy ufunc with ``out=``) rather than by
arithmetic:

- everything that depends only on the controls (wheel angle and its cos / sin / tan, the drive and brake factors)
  is computed once for all T steps in a few large operations before the time loop;
- inside the loop the state is component-major ``(K,)`` numpy slabs of one preallocated ``(7, T, K)`` buffer, every
  ufunc writes into a preallocated scratch array (``out=``) with 0-d float32 constants, and the front and rear axles
  share ``(2, K)`` arrays, so each tyre operation runs once for both;
- the pose (x, y, yaw) does not feed back into the dynamics, so it is integrated after the loop for all T steps at
  once (cumulative sums), not step by step;
- the tyre's ``where(|alpha| < tiny, tiny, alpha)`` is ``max(|alpha|, tiny)`` (the secant is even in alpha);
- constants are folded into Python floats.

Measured figures for each alternative are in BENCHMARKS.md (mppi section). The result matches ``vehicle.step``
to float32 rounding (tests/control).
"""

from __future__ import annotations

import math

import numpy as np

from costmap_data.sim.vehicle import GRAVITY, STATE_DIM, VehicleParams


class _Constants:
    """The model's constants for one rollout, as 0-d float32 arrays (the cheapest ufunc operand: 0.46 us per
    call against 0.71 us with a Python float)."""

    def __init__(self, p: VehicleParams, dt: float) -> None:
        def c(value: float) -> np.ndarray:
            return np.array(value, dtype=np.float32)

        grip_f, grip_r = p.mu * p.front_load, p.mu * p.rear_load
        lf, lr, m, iz = p.lf, p.lr, p.mass, p.iz
        decay = math.exp(-dt * p.roll_stiffness / p.roll_damping)
        self.sq_grip = np.array([[grip_f * grip_f], [grip_r * grip_r]], dtype=np.float32)
        self.one, self.zero, self.tiny = c(1.0), c(0.0), c(1e-6)
        self.vmin, self.stop = c(p.motor_power / p.motor_force), c(1.0 / p.stop_speed)
        self.share_f, self.share_r = c(p.front_force_share), c(1.0 - p.front_force_share)
        self.lim_f, self.nlim_f, self.lim_r, self.nlim_r = c(0.98 * grip_f), c(-0.98 * grip_f), c(0.98 * grip_r), \
            c(-0.98 * grip_r)
        self.low, self.inv_low, self.lf, self.lr, self.nlf = c(p.low_speed), c(1.0 / p.low_speed), c(lf), c(lr), \
            c(-lf)
        self.b, self.c, self.drag, self.roll = c(p.tyre_b), c(p.tyre_c), c(p.drag_coeff), \
            c(p.rolling_coeff * m * GRAVITY)
        self.inv_tau, self.inv_m, self.inv_iz = c(1.0 / p.kinematic_tau), c(1.0 / m), c(1.0 / iz)
        self.dt, self.ndt, self.lf2, self.lr2, self.det = c(dt), c(-dt), c(lf * lf), c(lr * lr), c(0.05)
        self.dt_m, self.lr_dt, self.lf_dt_iz, self.inv_dt = c(dt / m), c(lr * dt), c(lf * dt / iz), c(1.0 / dt)
        self.decay, self.half_dt = c(decay), c(0.5 * dt)
        self.roll_gain = c((1.0 - decay) * m * p.cg_height / p.roll_stiffness)


class _Scratch:
    """Buffers every step writes into (``out=``); the (2, K) ones hold the front axle in row 0, the rear in 1."""

    def __init__(self, k: int) -> None:
        f32 = np.float32
        self.fx, self.fxf, self.fxr = np.empty(k, f32), np.empty(k, f32), np.empty(k, f32)
        self.ax, self.peak, self.alpha, self.sec = (np.empty((2, k), f32) for _ in range(4))
        self.w = [np.empty(k, f32) for _ in range(6)]


def _control_rows(controls: np.ndarray, p: VehicleParams) -> list[tuple[np.ndarray, ...]]:
    """Per step: (cos delta, sin delta, delta, tan(delta) / L, drive factor, brake factor), for all T at once."""
    u = np.clip(controls, -1.0, 1.0).astype(np.float32, copy=False)
    steer, thr = u[0], u[1]
    delta = (p.max_steer_rad * steer).astype(np.float32)
    r_kin_coef = np.tan(delta) * np.float32(1.0 / p.wheelbase)  # yaw_rate_kin = vx * r_kin_coef
    drive_f = np.maximum(thr, 0.0) * np.float32(p.motor_power)  # drive = drive_f / max(|vx|, P / F)
    brake_f = np.maximum(-thr, 0.0) * np.float32(p.brake_force)  # brake = brake_f * tanh(vx / stop)
    return list(zip(np.cos(delta), np.sin(delta), delta, r_kin_coef, drive_f, brake_f, strict=True))


def rollout_bicycle(state: np.ndarray, controls: np.ndarray, p: VehicleParams, dt: float,
                    out: np.ndarray | None = None) -> np.ndarray:
    """States (7, T, K) (component-major) after each of ``controls`` (2, T, K) (component-major) from ``state`` (7,).

    float32 throughout; ``out`` (7, T, K) float32 is filled and returned when given.
    """
    t_steps, k = controls.shape[1:]
    if out is None:
        out = np.empty((STATE_DIM, t_steps, k), dtype=np.float32)
    consts, scratch = _Constants(p, dt), _Scratch(k)
    rows = _control_rows(controls, p)
    prev = tuple(np.full(k, v, dtype=np.float32) for v in np.asarray(state[3:], dtype=np.float32))
    for t in range(t_steps):
        new = (out[3, t], out[4, t], out[5, t], out[6, t])
        _step(consts, scratch, rows[t], prev, new)
        prev = new
    _integrate_pose(np.asarray(state[:3], dtype=np.float32), out, consts)
    return out


def _integrate_pose(pose0: np.ndarray, out: np.ndarray, c: _Constants) -> None:
    """x, y, yaw for all steps at once (the pose does not feed back into the dynamics), with the new velocities
    at the mid-step heading, as vehicle.step does."""
    yaw = np.cumsum(out[6], axis=0, dtype=np.float32, out=out[2])
    yaw *= c.dt
    yaw += pose0[2]
    yaw_mid = np.subtract(yaw, out[6] * c.half_dt)
    cy, sy = np.cos(yaw_mid), np.sin(yaw_mid)
    np.cumsum(out[4] * cy - out[5] * sy, axis=0, dtype=np.float32, out=out[0])
    np.cumsum(out[4] * sy + out[5] * cy, axis=0, dtype=np.float32, out=out[1])
    out[0] *= c.dt
    out[0] += pose0[0]
    out[1] *= c.dt
    out[1] += pose0[1]


def _step(k: _Constants, s: _Scratch, ctl: tuple[np.ndarray, ...], prev: tuple[np.ndarray, ...],
          new: tuple[np.ndarray, ...]) -> None:
    """One step of (roll, vx, vy, yaw rate) from ``prev`` into ``new`` (vehicle.step's equations, in place)."""
    mul, add, sub, div, mx, mn = np.multiply, np.add, np.subtract, np.divide, np.maximum, np.minimum
    cd, sd, dl, rkin_coef, drive_f, brake_f = ctl
    roll, vx, vy, r = prev
    oroll, ovx, ovy, orr = new
    fx, fxf, fxr, ax, peak, alpha, sec = s.fx, s.fxf, s.fxr, s.ax, s.peak, s.alpha, s.sec
    ax0, ax1, peak0, peak1, alpha0, alpha1, sec0, sec1 = ax[0], ax[1], peak[0], peak[1], alpha[0], alpha[1], \
        sec[0], sec[1]
    w1, w2, w3, w4, w5, w6 = s.w
    one, zero, tiny, sq_grip = k.one, k.zero, k.tiny, k.sq_grip
    # Longitudinal forces.
    abs_vx = np.abs(vx, out=w1)
    div(drive_f, mx(abs_vx, k.vmin, out=w2), out=fx)
    fade = np.tanh(mul(vx, k.stop, out=w3), out=w3)
    sub(fx, mul(brake_f, fade, out=w2), out=fx)
    mn(mx(mul(fx, k.share_f, out=fxf), k.nlim_f, out=fxf), k.lim_f, out=fxf)
    mn(mx(mul(fx, k.share_r, out=fxr), k.nlim_r, out=fxr), k.lim_r, out=fxr)
    # Lateral: both axles at once.
    inv_speed = div(one, mx(vx, k.low, out=w4), out=w5)
    grip = mn(mx(mul(vx, k.inv_low, out=w6), zero, out=w6), one, out=w6)
    mul(fxf, fxf, out=ax0)
    mul(fxr, fxr, out=ax1)
    np.sqrt(sub(sq_grip, ax, out=peak), out=peak)
    mul(peak, grip, out=peak)
    # alpha_f = delta - (vy + lf r) / speed ; alpha_r = (lr r - vy) / speed
    sub(dl, mul(add(mul(r, k.lf, out=alpha0), vy, out=alpha0), inv_speed, out=alpha0), out=alpha0)
    mul(sub(mul(r, k.lr, out=alpha1), vy, out=alpha1), inv_speed, out=alpha1)
    # Secant stiffness peak * sin(C atan(B a)) / a with a = max(|alpha|, tiny).
    mx(np.abs(alpha, out=ax), tiny, out=ax)
    np.sin(mul(np.arctan(mul(ax, k.b, out=sec), out=sec), k.c, out=sec), out=sec)
    div(mul(sec, peak, out=sec), ax, out=sec)
    cf, cr = sec0, sec1
    fyf = mul(cf, alpha0, out=ax0)
    # force_x = fxr + fxf cos_d - fyf sin_d - drag
    force_x = add(mul(fxf, cd, out=ax1), fxr, out=ax1)
    sub(force_x, mul(fyf, sd, out=w2), out=force_x)
    sub(force_x, mul(mul(vx, abs_vx, out=w1), k.drag, out=w1), out=force_x)
    sub(force_x, mul(fade, k.roll, out=w3), out=force_x)
    # Kinematic relaxation at low speed.
    kin = mul(sub(one, grip, out=w6), k.inv_tau, out=w6)
    r_kin = mul(vx, rkin_coef, out=w3)
    cfc = mul(cf, cd, out=fx)  # fx is free from here
    inv_ms = mul(inv_speed, k.inv_m, out=w1)
    inv_is = mul(inv_speed, k.inv_iz, out=w4)
    # (I - dt A) (vy, r)_new = (vy, r) + dt b  with the secant stiffnesses frozen.
    m11 = add(mul(add(mul(add(cfc, cr, out=alpha0), inv_ms, out=alpha0), kin, out=alpha0), k.dt,
                  out=alpha0), one, out=alpha0)
    m12 = add(mul(cfc, k.nlf, out=alpha1), mul(cr, k.lr, out=w2), out=alpha1)
    mul(sub(mul(m12, inv_ms, out=m12), vx, out=m12), k.ndt, out=m12)
    m21 = add(mul(cfc, k.nlf, out=w5), mul(cr, k.lr, out=w2), out=w5)
    mul(mul(m21, inv_is, out=m21), k.ndt, out=m21)
    m22 = add(mul(cfc, k.lf2, out=peak0), mul(cr, k.lr2, out=w2), out=peak0)
    add(mul(add(mul(m22, inv_is, out=m22), kin, out=m22), k.dt, out=m22), one, out=m22)
    g = add(mul(cfc, dl, out=cfc), mul(fxf, sd, out=w2), out=cfc)
    rhs1 = add(mul(g, k.dt_m, out=peak1), vy, out=peak1)
    add(rhs1, mul(kin, mul(r_kin, k.lr_dt, out=w2), out=w2), out=rhs1)
    rhs2 = add(mul(g, k.lf_dt_iz, out=g), r, out=g)
    add(rhs2, mul(kin, mul(r_kin, k.dt, out=w2), out=w2), out=rhs2)
    det = sub(mul(m11, m22, out=w4), mul(m12, m21, out=w2), out=w4)
    mx(det, k.det, out=det)
    # vx_new = vx + dt (force_x / m + vy r)
    vx_new = add(mul(force_x, k.dt_m, out=ovx), vx, out=ovx)
    add(vx_new, mul(mul(vy, r, out=w2), k.dt, out=w2), out=vx_new)
    vy_new = div(sub(mul(m22, rhs1, out=ovy), mul(m12, rhs2, out=w2), out=ovy), det, out=ovy)
    r_new = div(sub(mul(m11, rhs2, out=orr), mul(m21, rhs1, out=w2), out=orr), det, out=orr)
    # Roll: exact first-order response to this step's lateral acceleration.
    ay = mul(sub(vy_new, vy, out=w2), k.inv_dt, out=w2)
    add(ay, mul(vx, r_new, out=w3), out=ay)
    add(mul(roll, k.decay, out=oroll), mul(ay, k.roll_gain, out=w2), out=oroll)
