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


def rollout_bicycle(state: np.ndarray, controls: np.ndarray, p: VehicleParams, dt: float,
                    out: np.ndarray | None = None) -> np.ndarray:
    """States (7, T, K) (component-major) after each of ``controls`` (2, T, K) (component-major) from ``state`` (7,).

    float32 throughout; ``out`` (7, T, K) float32 is filled and returned when given.
    """
    t_steps, k = controls.shape[1:]
    f32 = np.float32
    if out is None:
        out = np.empty((STATE_DIM, t_steps, k), dtype=f32)
    u = np.clip(controls, -1.0, 1.0).astype(f32, copy=False)
    steer, thr = u[0], u[1]
    delta = (p.max_steer_rad * steer).astype(f32)
    cos_d, sin_d = np.cos(delta), np.sin(delta)
    r_kin_coef = np.tan(delta) * f32(1.0 / p.wheelbase)  # yaw_rate_kin = vx * r_kin_coef
    drive_f = np.maximum(thr, 0.0) * f32(p.motor_power)  # drive = drive_f / max(|vx|, P / F)
    brake_f = np.maximum(-thr, 0.0) * f32(p.brake_force)  # brake = brake_f * tanh(vx / stop)
    grip_f, grip_r = p.mu * p.front_load, p.mu * p.rear_load
    sq_grip = np.array([[grip_f * grip_f], [grip_r * grip_r]], dtype=f32)
    share_f, share_r = p.front_force_share, 1.0 - p.front_force_share
    lim_f, lim_r = 0.98 * grip_f, 0.98 * grip_r
    v_min_drive = p.motor_power / p.motor_force
    lf, lr, m, iz = p.lf, p.lr, p.mass, p.iz
    roll_c = p.rolling_coeff * m * GRAVITY
    decay = math.exp(-dt * p.roll_stiffness / p.roll_damping)
    roll_gain = (1.0 - decay) * m * p.cg_height / p.roll_stiffness
    b_c = p.tyre_b

    # Scratch buffers reused every step; constants as 0-d float32 arrays (the cheapest ufunc operand).
    fx, fxf, fxr = np.empty(k, f32), np.empty(k, f32), np.empty(k, f32)
    ax, peak, alpha, sec = (np.empty((2, k), f32) for _ in range(4))  # row 0 front axle, row 1 rear
    ax0, ax1, peak0, peak1, alpha0, alpha1, sec0, sec1 = ax[0], ax[1], peak[0], peak[1], alpha[0], alpha[1], \
        sec[0], sec[1]
    w1, w2, w3, w4, w5, w6 = (np.empty(k, f32) for _ in range(6))

    def c(value: float) -> np.ndarray:
        return np.array(value, dtype=f32)

    one, zero, tiny = c(1.0), c(0.0), c(1e-6)
    c_vmin, c_stop, c_share_f, c_share_r = c(v_min_drive), c(1.0 / p.stop_speed), c(share_f), c(share_r)
    c_lim_f, c_nlim_f, c_lim_r, c_nlim_r = c(lim_f), c(-lim_f), c(lim_r), c(-lim_r)
    c_low, c_inv_low, c_lf, c_lr, c_nlf = c(p.low_speed), c(1.0 / p.low_speed), c(lf), c(lr), c(-lf)
    c_b, c_c, c_drag, c_roll = c(b_c), c(p.tyre_c), c(p.drag_coeff), c(roll_c)
    c_inv_tau, c_inv_m, c_inv_iz = c(1.0 / p.kinematic_tau), c(1.0 / m), c(1.0 / iz)
    c_dt, c_ndt, c_lf2, c_lr2, c_det = c(dt), c(-dt), c(lf * lf), c(lr * lr), c(0.05)
    c_dt_m, c_lr_dt, c_lf_dt_iz, c_inv_dt = c(dt / m), c(lr * dt), c(lf * dt / iz), c(1.0 / dt)
    c_decay, c_roll_gain, c_half_dt = c(decay), c(roll_gain), c(0.5 * dt)
    mul, add, sub, div, mx, mn = np.multiply, np.add, np.subtract, np.divide, np.maximum, np.minimum
    cos_rows, sin_rows, delta_rows = list(cos_d), list(sin_d), list(delta)
    rkin_rows, drive_rows, brake_rows = list(r_kin_coef), list(drive_f), list(brake_f)
    rows = [[out[i, t] for i in range(3, STATE_DIM)] for t in range(t_steps)]

    roll, vx, vy, r = (np.full(k, v, dtype=f32) for v in np.asarray(state[3:], dtype=f32))
    for t in range(t_steps):
        cd, sd, dl = cos_rows[t], sin_rows[t], delta_rows[t]
        oroll, ovx, ovy, orr = rows[t]
        # Longitudinal forces.
        abs_vx = np.abs(vx, out=w1)
        div(drive_rows[t], mx(abs_vx, c_vmin, out=w2), out=fx)
        fade = np.tanh(mul(vx, c_stop, out=w3), out=w3)
        sub(fx, mul(brake_rows[t], fade, out=w2), out=fx)
        mn(mx(mul(fx, c_share_f, out=fxf), c_nlim_f, out=fxf), c_lim_f, out=fxf)
        mn(mx(mul(fx, c_share_r, out=fxr), c_nlim_r, out=fxr), c_lim_r, out=fxr)
        # Lateral: both axles at once.
        inv_speed = div(one, mx(vx, c_low, out=w4), out=w5)
        grip = mn(mx(mul(vx, c_inv_low, out=w6), zero, out=w6), one, out=w6)
        mul(fxf, fxf, out=ax0)
        mul(fxr, fxr, out=ax1)
        np.sqrt(sub(sq_grip, ax, out=peak), out=peak)
        mul(peak, grip, out=peak)
        # alpha_f = delta - (vy + lf r) / speed ; alpha_r = (lr r - vy) / speed
        sub(dl, mul(add(mul(r, c_lf, out=alpha0), vy, out=alpha0), inv_speed, out=alpha0), out=alpha0)
        mul(sub(mul(r, c_lr, out=alpha1), vy, out=alpha1), inv_speed, out=alpha1)
        # Secant stiffness peak * sin(C atan(B a)) / a with a = max(|alpha|, tiny).
        mx(np.abs(alpha, out=ax), tiny, out=ax)
        np.sin(mul(np.arctan(mul(ax, c_b, out=sec), out=sec), c_c, out=sec), out=sec)
        div(mul(sec, peak, out=sec), ax, out=sec)
        cf, cr = sec0, sec1
        fyf = mul(cf, alpha0, out=ax0)
        # force_x = fxr + fxf cos_d - fyf sin_d - drag
        force_x = add(mul(fxf, cd, out=ax1), fxr, out=ax1)
        sub(force_x, mul(fyf, sd, out=w2), out=force_x)
        sub(force_x, mul(mul(vx, abs_vx, out=w1), c_drag, out=w1), out=force_x)
        sub(force_x, mul(fade, c_roll, out=w3), out=force_x)
        # Kinematic relaxation at low speed.
        kin = mul(sub(one, grip, out=w6), c_inv_tau, out=w6)
        r_kin = mul(vx, rkin_rows[t], out=w3)
        cfc = mul(cf, cd, out=fx)  # fx is free from here
        inv_ms = mul(inv_speed, c_inv_m, out=w1)
        inv_is = mul(inv_speed, c_inv_iz, out=w4)
        # (I - dt A) (vy, r)_new = (vy, r) + dt b  with the secant stiffnesses frozen.
        m11 = add(mul(add(mul(add(cfc, cr, out=alpha0), inv_ms, out=alpha0), kin, out=alpha0), c_dt,
                      out=alpha0), one, out=alpha0)
        m12 = add(mul(cfc, c_nlf, out=alpha1), mul(cr, c_lr, out=w2), out=alpha1)
        mul(sub(mul(m12, inv_ms, out=m12), vx, out=m12), c_ndt, out=m12)
        m21 = add(mul(cfc, c_nlf, out=w5), mul(cr, c_lr, out=w2), out=w5)
        mul(mul(m21, inv_is, out=m21), c_ndt, out=m21)
        m22 = add(mul(cfc, c_lf2, out=peak0), mul(cr, c_lr2, out=w2), out=peak0)
        add(mul(add(mul(m22, inv_is, out=m22), kin, out=m22), c_dt, out=m22), one, out=m22)
        g = add(mul(cfc, dl, out=cfc), mul(fxf, sd, out=w2), out=cfc)
        rhs1 = add(mul(g, c_dt_m, out=peak1), vy, out=peak1)
        add(rhs1, mul(kin, mul(r_kin, c_lr_dt, out=w2), out=w2), out=rhs1)
        rhs2 = add(mul(g, c_lf_dt_iz, out=g), r, out=g)
        add(rhs2, mul(kin, mul(r_kin, c_dt, out=w2), out=w2), out=rhs2)
        det = sub(mul(m11, m22, out=w4), mul(m12, m21, out=w2), out=w4)
        mx(det, c_det, out=det)
        # vx_new = vx + dt (force_x / m + vy r)
        vx_new = add(mul(force_x, c_dt_m, out=ovx), vx, out=ovx)
        add(vx_new, mul(mul(vy, r, out=w2), c_dt, out=w2), out=vx_new)
        vy_new = div(sub(mul(m22, rhs1, out=ovy), mul(m12, rhs2, out=w2), out=ovy), det, out=ovy)
        r_new = div(sub(mul(m11, rhs2, out=orr), mul(m21, rhs1, out=w2), out=orr), det, out=orr)
        # Roll: exact first-order response to this step's lateral acceleration.
        ay = mul(sub(vy_new, vy, out=w2), c_inv_dt, out=w2)
        add(ay, mul(vx, r_new, out=w3), out=ay)
        add(mul(roll, c_decay, out=oroll), mul(ay, c_roll_gain, out=w2), out=oroll)
        roll, vx, vy, r = oroll, ovx, ovy, orr
    # The pose does not feed back into the dynamics: integrate it for all steps at once, with the new velocities
    # at the mid-step heading, as vehicle.step does.
    x0, y0, yaw0 = (f32(v) for v in np.asarray(state[:3], dtype=f32))
    yaw = np.cumsum(out[6], axis=0, dtype=f32, out=out[2])
    yaw *= c_dt
    yaw += yaw0
    yaw_mid = np.subtract(yaw, out[6] * c_half_dt)
    cy, sy = np.cos(yaw_mid), np.sin(yaw_mid)
    np.cumsum(out[4] * cy - out[5] * sy, axis=0, dtype=f32, out=out[0])
    np.cumsum(out[4] * sy + out[5] * cy, axis=0, dtype=f32, out=out[1])
    out[0] *= c_dt
    out[0] += x0
    out[1] *= c_dt
    out[1] += y0
    return out
