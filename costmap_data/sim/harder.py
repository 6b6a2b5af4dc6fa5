"""The geometry that makes the synthetic camera harder to label: suspension pitch (in :mod:`costmap_data.sim.truth`),
smooth ground undulation, camera-mount tolerance between runs, survey error, and the label error they cause.

The labels keep the paper's flat-ground homography with the surveyed boundaries and the nominal rig
(``rig/extrinsics.yaml``). The world the camera sees differs:

- :class:`Terrain`: the ground is ``z = h(x, y)``, a sum of a few plane waves (wavelengths of tens of metres,
  RMS height ``amplitude``); the car rides on it (its base_link height, pitch and roll follow the slope).
- :func:`perturb_mount`: each run's camera sits up to ``pitch_deg`` off the nominal pitch and up to ``offset_m``
  off the nominal position (a remounted camera), while the extrinsics file keeps the nominal mount.
- :func:`perturb_boundaries`: the visible edges (pipes, tyres, ...) lie ``0.1-0.2`` m off the surveyed lines, a
  smooth random offset along each boundary.

:func:`label_errors` measures, per frame, how far the flat-ground label of a pixel is from the ground point the
camera really sees there: for a grid of pixels, the nominal camera's ray at the true pose meets the plane z = 0
(the label's ground point) and the true camera's ray meets the terrain (:meth:`Terrain.intersect`, Newton's
method from the plane); the distance between the two points (m) and between the pixel and the nominal
projection of the true point (px) are summarised by their median and 90th percentile over the pixels whose
label point lies within ``max_range_m``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from costmap_data.types import F64


@dataclass(frozen=True)
class Terrain:
    """Ground height ``h(x, y) = sum_k a_k sin(kx_k x + ky_k y + phi_k)`` (m); empty: flat."""

    amplitude: F64
    kx: F64
    ky: F64
    phase: F64

    @classmethod
    def flat(cls) -> Terrain:
        z = np.zeros(0)
        return cls(z, z, z, z)

    @classmethod
    def random(cls, rng: np.random.Generator, rms_m: float, wavelength_m: tuple[float, float] = (15.0, 60.0),
               waves: int = 5) -> Terrain:
        """``waves`` plane waves in random directions, wavelengths log-uniform in ``wavelength_m``, scaled to an
        RMS height of ``rms_m``."""
        if rms_m <= 0:
            return cls.flat()
        lam = np.exp(rng.uniform(np.log(wavelength_m[0]), np.log(wavelength_m[1]), waves))
        ang = rng.uniform(0.0, 2 * np.pi, waves)
        amp = rng.uniform(0.3, 1.0, waves) * lam / lam.max()  # longer waves are higher (a smooth field)
        amp *= rms_m / np.sqrt(0.5 * np.sum(amp ** 2))
        k = 2 * np.pi / lam
        return cls(amp, k * np.cos(ang), k * np.sin(ang), rng.uniform(0.0, 2 * np.pi, waves))

    @property
    def is_flat(self) -> bool:
        return len(self.amplitude) == 0

    def height(self, x: Any, y: Any) -> F64:
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        out = np.zeros(np.broadcast(x, y).shape)
        for a, kx, ky, ph in zip(self.amplitude, self.kx, self.ky, self.phase, strict=True):
            out += a * np.sin(kx * x + ky * y + ph)
        return out

    def gradient(self, x: Any, y: Any) -> tuple[F64, F64]:
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        gx = np.zeros(np.broadcast(x, y).shape)
        gy = np.zeros_like(gx)
        for a, kx, ky, ph in zip(self.amplitude, self.kx, self.ky, self.phase, strict=True):
            c = a * np.cos(kx * x + ky * y + ph)
            gx += kx * c
            gy += ky * c
        return gx, gy

    def intersect(self, origin: F64, dirs: F64, iterations: int = 6) -> tuple[F64, NDArray[np.bool_]]:
        """Points ``(..., 3)`` where rays ``origin + t dirs`` (map) meet the ground, and which rays do (t > 0).

        Newton's method on ``f(t) = z(t) - h(x(t), y(t))`` from the plane z = 0 hit; converges in 3-4 steps for
        these gentle slopes (slope * cot(depression) < 1 for every ray that reaches the ground within ~100 m).
        """
        o = np.asarray(origin, np.float64)
        d = np.asarray(dirs, np.float64)
        dz = d[..., 2]
        down = dz < -1e-9
        t = np.where(down, -o[2] / np.where(down, dz, -1.0), np.nan)
        if not self.is_flat:
            for _ in range(iterations):
                x, y = o[0] + t * d[..., 0], o[1] + t * d[..., 1]
                f = o[2] + t * dz - self.height(x, y)
                gx, gy = self.gradient(x, y)
                fp = dz - gx * d[..., 0] - gy * d[..., 1]
                t = t - f / np.where(np.abs(fp) > 1e-9, fp, -1e-9)
        ok = down & np.isfinite(t) & (t > 0)
        return o + t[..., None] * d, ok


def ride(position: F64, rpy: F64, terrain: Terrain) -> tuple[F64, F64]:
    """Position and rpy of a car standing on ``terrain``: z = h, pitch and roll from the slope added to the
    body's own (suspension) pitch and roll."""
    if terrain.is_flat:
        return position, rpy
    x, y, yaw = position[:, 0], position[:, 1], rpy[:, 2]
    gx, gy = terrain.gradient(x, y)
    fwd = gx * np.cos(yaw) + gy * np.sin(yaw)  # dh/ds along the heading
    left = -gx * np.sin(yaw) + gy * np.cos(yaw)
    pos = position.copy()
    pos[:, 2] = terrain.height(x, y)
    out = rpy.copy()
    out[:, 1] += -np.arctan(fwd)  # uphill: nose up (ROS pitch < 0)
    out[:, 0] += np.arctan(left)  # left side higher: roll > 0
    return pos, out


def perturb_mount(rig: Any, rng: np.random.Generator, pitch_deg: float = 1.0, offset_m: float = 0.01) -> Any:
    """``rig`` with its camera tilted by up to ``pitch_deg`` (about the optical x axis) and moved by up to
    ``offset_m`` per axis (base_link)."""
    from costmap_data.geometry.rotations import rot_from_rpy

    T = np.array(rig.base_T_camera, dtype=np.float64)
    d = np.deg2rad(rng.uniform(-pitch_deg, pitch_deg))
    T[:3, :3] = T[:3, :3] @ rot_from_rpy([d, 0.0, 0.0])  # optical x (right): tilts the view up/down
    T[:3, 3] += rng.uniform(-offset_m, offset_m, 3)
    return replace(rig, base_T_camera=T)


def perturb_boundaries(track: Any, rng: np.random.Generator, error_m: tuple[float, float] = (0.1, 0.2)) -> Any:
    """The track whose boundaries are moved along their normals by a smooth offset of peak ``error_m``."""
    from costmap_data.track import Track

    rings = []
    for ring in (np.asarray(track.inner, np.float64), np.asarray(track.outer, np.float64)):
        seg = np.linalg.norm(np.diff(np.vstack([ring, ring[:1]]), axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])[:-1]
        per = float(s[-1] + seg[-1])
        e = np.zeros(len(ring))
        for waves in range(1, 1 + max(2, int(per / 8.0))):  # wavelengths down to ~8 m
            e += rng.standard_normal() / waves * np.sin(2 * np.pi * waves * s / per + rng.uniform(0, 2 * np.pi))
        e *= rng.uniform(*error_m) / max(float(np.abs(e).max()), 1e-9)
        t = np.roll(ring, -1, axis=0) - np.roll(ring, 1, axis=0)
        n = np.column_stack([-t[:, 1], t[:, 0]]) / (np.linalg.norm(t, axis=1, keepdims=True) + 1e-12)
        rings.append(ring + n * e[:, None])
    return Track(rings[0], rings[1], name=f"{track.name}-as-built", datum=track.datum)


def _visible_track(track: Any, rng: np.random.Generator, error_m: float) -> tuple[Any, float]:
    """:func:`perturb_boundaries` at ``error_m``, halved until the moved boundaries are still a valid track
    (the inner edge of a tight corner can fold); ``(track, error used)``."""
    from costmap_data.track import BoundaryError

    err = error_m
    for _ in range(4):
        try:
            return perturb_boundaries(track, rng, (err, err)), err
        except BoundaryError:
            err *= 0.5
    return track, 0.0


def label_errors(camera: Any, base_T_nominal: F64, base_T_true: F64, map_T_base: F64, terrain: Terrain,
                 grid: tuple[int, int] = (32, 24), max_range_m: float = 15.0) -> F64:
    """``(N, 4)``: per frame median and 90th percentile of the label error in metres, then in pixels (see the
    module docstring); NaN where no sampled pixel sees the ground within ``max_range_m``.

    ``camera`` is the camera model at the logged size; ``map_T_base`` ``(N, 4, 4)`` the true poses (with the
    terrain's height and slope in them).
    """
    from costmap_data.geometry.rotations import invert_se3

    gw, gh = grid
    u, v = np.meshgrid((np.arange(gw) + 0.5) * camera.width / gw - 0.5, (np.arange(gh) + 0.5) * camera.height / gh
                       - 0.5)
    rays, ok_px = camera.unproject(np.stack([u.ravel(), v.ravel()], axis=-1))
    rays = rays[ok_px]
    out = np.full((len(map_T_base), 4), np.nan)
    for k, T in enumerate(np.asarray(map_T_base, np.float64)):
        flat = T.copy()  # the label: the car's pose put on the plane z = 0 (base_link z = 0 is the ground)
        flat[2, 3] = 0.0
        nominal = flat @ base_T_nominal
        true = T @ base_T_true
        p_lab, ok_l = Terrain.flat().intersect(nominal[:3, 3], rays @ nominal[:3, :3].T)
        p_true, ok_t = terrain.intersect(true[:3, 3], rays @ true[:3, :3].T)
        near = np.linalg.norm(p_lab[:, :2] - nominal[:2, 3], axis=1) < max_range_m
        sel = ok_l & ok_t & near
        if not sel.any():
            continue
        err_m = np.linalg.norm(p_lab[sel, :2] - p_true[sel, :2], axis=1)
        on_plane = np.column_stack([p_true[sel, :2], np.zeros(int(sel.sum()))])
        cam_T_map = invert_se3(nominal)
        uv, okp = camera.project(on_plane @ cam_T_map[:3, :3].T + cam_T_map[:3, 3])
        px = np.column_stack([u.ravel(), v.ravel()])[ok_px][sel]
        err_px = np.linalg.norm(uv - px, axis=1)[okp]
        out[k, :2] = np.percentile(err_m, [50, 90])
        if okp.any():
            out[k, 2:] = np.percentile(err_px, [50, 90])
    return out


def ride_trajectory(traj: Any, terrain: Terrain, hz: float) -> Any:
    """``traj`` (a :class:`~costmap_data.sim.sensors.Trajectory` at ``hz``) put on ``terrain``: height, slope pitch
    and roll (:func:`ride`), and the vertical velocity, acceleration and body rates that go with them."""
    from costmap_data.sim.sensors import body_rates, euler_rates

    if terrain.is_flat:
        return traj
    pos, rpy = ride(traj.position, traj.rpy, terrain)
    dt = 1.0 / hz
    vel = traj.velocity_map.copy()
    acc = traj.acceleration_map.copy()
    vel[:, 2] = np.gradient(pos[:, 2], dt)
    acc[:, 2] = np.gradient(vel[:, 2], dt)
    rates = euler_rates(traj.rpy, traj.angular_velocity_body)
    extra = np.gradient(np.unwrap(rpy - traj.rpy, axis=0), dt, axis=0)
    return replace(traj, position=pos, rpy=rpy, velocity_map=vel, acceleration_map=acc,
                   angular_velocity_body=body_rates(rpy, rates + extra))


@dataclass(frozen=True)
class HarderGeometry:
    """One run's geometry: the camera mount it really has, the visible edges, the terrain, the pitch gain."""

    render_rig: Any
    visible_track: Any
    terrain: Terrain
    pitch_per_accel: float
    mount_pitch_deg: float
    survey_error_m: float

    def attrs(self) -> dict[str, Any]:
        """Truth-file attributes that describe it."""
        rms = float(np.sqrt(0.5 * np.sum(self.terrain.amplitude ** 2))) if not self.terrain.is_flat else 0.0
        return {"mount_pitch_error_deg": self.mount_pitch_deg, "survey_error_m": self.survey_error_m,
                "terrain_rms_m": rms, "pitch_per_accel": self.pitch_per_accel,
                "base_T_camera_true": np.asarray(self.render_rig.base_T_camera).reshape(16).tolist()}


def draw_geometry(rig: Any, track: Any, rng: np.random.Generator, terrain_rms_m: tuple[float, float] = (0.01, 0.12),
                  pitch_deg: float = 1.0, offset_m: float = 0.01,
                  survey_error_m: tuple[float, float] = (0.1, 0.2)) -> HarderGeometry:
    """Draw a run's :class:`HarderGeometry` (RMS terrain height log-uniform in ``terrain_rms_m``: a few cm to
    ~0.3 m peak over tens of metres)."""
    true_rig = perturb_mount(rig, rng, pitch_deg, offset_m)
    rel = np.linalg.inv(rig.base_T_camera) @ true_rig.base_T_camera
    mount_deg = float(np.degrees(np.arctan2(rel[2, 1], rel[2, 2])))
    lo, hi = survey_error_m
    err = float(rng.uniform(lo, hi))
    visible, err = _visible_track(track, rng, err)
    lo_t, hi_t = max(terrain_rms_m[0], 1e-4), terrain_rms_m[1]
    rms = float(np.exp(rng.uniform(np.log(lo_t), np.log(max(hi_t, lo_t))))) if hi_t > 0 else 0.0
    terrain = Terrain.random(rng, rms)
    return HarderGeometry(true_rig, visible, terrain, float(0.004 * rng.uniform(0.7, 1.3)), mount_deg, err)
