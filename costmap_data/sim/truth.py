"""Ground truth of a synthetic run: the true motion (:func:`simulate_drive`) and ``OUT/truth/<run>.h5`` (schema
``costmap-data/truth``), written and read.

Groups (first axis = sample, sorted by time):

- ``camera``: one row per camera frame. ``stamp_ns`` is the frame's true capture time on the vehicle (IMU) clock;
  ``header_stamp_ns`` the stamp the camera wrote (``stamp_ns + camera_offset_ns``, plus any injected clock jump);
  ``log_time_ns`` when the recorder logged it.
- ``imu``: the simulation grid (200 Hz); ``stamp_ns`` on the vehicle clock.

Each group holds ``position`` (N, 3) m in ``map``, ``quaternion`` (N, 4) xyzw map←base_link, ``rpy`` (N, 3) rad,
``velocity_body`` (N, 3) m/s and ``angular_velocity_body`` (N, 3) rad/s in base_link, ``steering``, ``throttle``
(N,). Root attributes: ``camera_offset_ns`` (header − true time, before any jump), ``seed``, ``run``, ``run_index``,
``direction``, ``target_speed_mps``, ``map_T_odom`` (16 values, row-major: the state estimate's frame in map),
``camera_time_jump`` and ``gps_dropouts`` (JSON), ``datum`` (JSON), ``image_size`` [w, h], ``bag`` (path relative
to OUT).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.sim.sensors import CameraTiming, Trajectory

GROUP_FIELDS = ("stamp_ns", "position", "quaternion", "rpy", "velocity_body", "angular_velocity_body",
                "steering", "throttle")


def simulate_drive(
    track: Any, direction: str, speed: float, rng: np.random.Generator, *, duration_s: float, start_ns: int,
    hz: int = 200, pitch_per_accel: float = 0.0, suspension_hz: float = 2.5,
) -> Trajectory:
    """Drive ``track`` with the human-like driver and the dynamic bicycle at ``hz`` for ``duration_s`` seconds.

    Returns the true trajectory of ``base_link`` (the centre of gravity on the ground; roll from the vehicle's
    roll state, pitch 0 on the flat track) with stamps ``start_ns + k / hz``. Controls are held over each step; the
    accelerations and rates are the model's derivatives at each sample. Raises ``FloatingPointError`` if the
    simulation diverges.

    ``pitch_per_accel`` (rad per m/s², > 0) gives the body a suspension pitch: the steady pitch is
    ``-pitch_per_accel * a_x`` (nose up when accelerating, down when braking; ROS pitch > 0 is nose down), reached
    through a critically damped second-order response of natural frequency ``suspension_hz``. 0: pitch stays 0.
    """
    from costmap_data.sim.driver import HumanDriver
    from costmap_data.sim.sensors import NS, body_rates
    from costmap_data.sim.vehicle import VehicleParams, body_acceleration, derivatives, step

    params = VehicleParams()
    driver = HumanDriver(track, direction, speed, rng, vehicle=params)
    n = int(round(duration_s * hz))
    dt = 1.0 / hz
    states = np.empty((n + 1, 7))
    controls = np.empty((n + 1, 2))
    states[0] = driver.initial_state()
    for k in range(n + 1):
        controls[k] = driver.control(states[k], k * dt)
        if k < n:
            states[k + 1] = step(states[k], controls[k], params, dt)
    if not np.all(np.isfinite(states)):
        raise FloatingPointError("the vehicle simulation diverged (non-finite state)")
    deriv = derivatives(states, controls, params)
    ax, ay = body_acceleration(states, controls, params)
    yaw, roll, vx, vy = states[:, 2], states[:, 3], states[:, 4], states[:, 5]
    cy, sy = np.cos(yaw), np.sin(yaw)
    zeros = np.zeros(n + 1)
    pitch, pitch_rate = suspension_pitch(ax, dt, pitch_per_accel, suspension_hz)
    rpy = np.stack([roll, pitch, np.angle(np.exp(1j * yaw))], axis=-1)
    return Trajectory(
        t_ns=start_ns + np.round(np.arange(n + 1) * (NS / hz)).astype(np.int64),
        position=np.stack([states[:, 0], states[:, 1], zeros], axis=-1),
        rpy=rpy,
        velocity_map=np.stack([vx * cy - vy * sy, vx * sy + vy * cy, zeros], axis=-1),
        acceleration_map=np.stack([ax * cy - ay * sy, ax * sy + ay * cy, zeros], axis=-1),
        angular_velocity_body=body_rates(rpy, np.stack([deriv[:, 3], pitch_rate, states[:, 6]], axis=-1)),
        steering=controls[:, 0].copy(),
        throttle=controls[:, 1].copy(),
    )


def suspension_pitch(ax: np.ndarray, dt: float, gain: float, hz: float) -> tuple[np.ndarray, np.ndarray]:
    """``(pitch, pitch rate)`` of a critically damped suspension driven by ``-gain * ax`` (see
    :func:`simulate_drive`); exact discretisation of the second-order system, starting at rest."""
    n = len(ax)
    if gain == 0.0:
        return np.zeros(n), np.zeros(n)
    w = 2.0 * np.pi * hz
    target = -gain * np.asarray(ax, dtype=np.float64)
    # state (p, q = dp/dt): p'' = w^2 (u - p) - 2 w p'; matrix exponential of [[0, 1], [-w^2, -2w]] over dt
    e = np.exp(-w * dt)
    a = np.array([[(1 + w * dt) * e, dt * e], [-w * w * dt * e, (1 - w * dt) * e]])
    b = np.array([1.0 - (1 + w * dt) * e, w * w * dt * e])
    p, q = target[0], 0.0
    out = np.empty((n, 2))
    for k in range(n):
        out[k] = (p, q)
        p, q = a[0, 0] * p + a[0, 1] * q + b[0] * target[k], a[1, 0] * p + a[1, 1] * q + b[1] * target[k]
    return out[:, 0], out[:, 1]


def group_of(traj: Trajectory) -> dict[str, np.ndarray]:
    """The truth datasets of one group from a (sampled) trajectory."""
    return {
        "stamp_ns": np.asarray(traj.t_ns, dtype=np.int64),
        "position": traj.position.astype(np.float64),
        "quaternion": traj.quaternion(),
        "rpy": traj.rpy.astype(np.float64),
        "velocity_body": traj.velocity_body(),
        "angular_velocity_body": traj.angular_velocity_body.astype(np.float64),
        "steering": traj.steering.astype(np.float64),
        "throttle": traj.throttle.astype(np.float64),
    }


def write_truth(
    path: Path, *, traj: Trajectory, camera: Trajectory, timing: CameraTiming, config: Any, inputs: list[Path],
    attrs: dict[str, Any], camera_extra: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write ``truth/<run>.h5`` atomically through the shard writer; ``attrs`` become root attributes;
    ``camera_extra`` more per-frame datasets of the camera group (harder worlds: ``label_error_m`` and
    ``label_error_px`` (N, 2), median and 90th percentile of the flat-ground label's error, see
    :func:`costmap_data.sim.harder.label_errors`)."""
    from costmap_data.shards.layout import TRUTH_SCHEMA
    from costmap_data.shards.writer import write_file

    cam = group_of(camera)
    cam["header_stamp_ns"] = np.asarray(timing.stamp_ns, dtype=np.int64)
    cam["log_time_ns"] = np.asarray(timing.log_time_ns, dtype=np.int64)
    cam.update(camera_extra or {})
    return write_file(
        path, TRUTH_SCHEMA, config=config, inputs=inputs, groups={"camera": cam, "imu": group_of(traj)},
        attrs=attrs, created_ns=int(traj.t_ns[0]),  # the run's own start: same seed, same bytes
    )


@dataclass
class Truth:
    """A truth file in memory: ``camera`` and ``imu`` dicts of arrays, root ``attrs``."""

    camera: dict[str, np.ndarray]
    imu: dict[str, np.ndarray]
    attrs: dict[str, Any]

    @property
    def camera_offset_ns(self) -> int:
        return int(self.attrs["camera_offset_ns"])

    @property
    def map_T_odom(self) -> np.ndarray:
        return np.asarray(self.attrs["map_T_odom"], dtype=np.float64).reshape(4, 4)


def read_truth(path: Path) -> Truth:
    """Read a truth file (checked by the shard reader: schema, version, completeness)."""
    from costmap_data.shards.layout import TRUTH_SCHEMA
    from costmap_data.shards.reader import open_shard

    with open_shard(Path(path), TRUTH_SCHEMA) as shard:
        groups = {g: {k: np.asarray(v[()]) for k, v in shard.group(g).items()} for g in ("camera", "imu")}
        attrs = dict(shard.attrs)
    for key in ("camera_time_jump", "gps_dropouts", "datum"):
        if isinstance(attrs.get(key), str):
            attrs[key] = json.loads(attrs[key])
    return Truth(camera=groups["camera"], imu=groups["imu"], attrs=attrs)
