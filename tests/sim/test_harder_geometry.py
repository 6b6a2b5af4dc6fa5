"""Harder geometry: suspension pitch follows the acceleration, the label error is zero on flat ground with the
nominal mount, and on undulating ground the recorded label error matches an independent ray march."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.geometry.rig import default_rig
from costmap_data.geometry.rotations import pose_matrix
from costmap_data.sim.harder import Terrain, label_errors, perturb_mount, ride
from costmap_data.sim.truth import suspension_pitch

RIG = default_rig().scaled(320, 256)


def test_pitch_follows_the_sign_of_acceleration() -> None:
    dt = 1 / 200
    ax = np.concatenate([np.zeros(100), np.full(400, 3.0), np.full(400, -4.0)])
    pitch, rate = suspension_pitch(ax, dt, 0.004, 2.5)
    assert np.all(pitch[:100] == 0.0)
    assert pitch[450] < 0 and abs(pitch[450] + 0.004 * 3.0) < 1e-4  # accelerating: nose up (ROS pitch < 0)
    assert pitch[880] > 0 and abs(pitch[880] - 0.004 * 4.0) < 1e-4  # braking: nose down
    smooth = 3.0 * np.sin(np.arange(2000) * dt * 2.0)  # the rate state is the derivative of the pitch
    p2, r2 = suspension_pitch(smooth, dt, 0.004, 2.5)
    np.testing.assert_allclose(r2[1:-1], np.gradient(p2, dt)[1:-1], atol=1e-4)


def test_simulated_drive_pitch_correlates_with_braking_and_accelerating() -> None:
    from costmap_data.sim.truth import simulate_drive
    from costmap_data.sim.vehicle import VehicleParams, body_acceleration  # noqa: F401
    from costmap_data.track import builtin_track

    traj = simulate_drive(builtin_track(), "ccw", 6.0, np.random.default_rng(0), duration_s=12.0, start_ns=0,
                          pitch_per_accel=0.004)
    ax_body = np.einsum("nji,nj->ni", traj.rotation(), traj.acceleration_map)[:, 0]
    pitch = traj.rpy[:, 1]
    strong = np.abs(ax_body) > 1.0
    assert strong.sum() > 100
    agree = np.mean(np.sign(pitch[strong]) == -np.sign(ax_body[strong]))
    assert agree > 0.85, agree
    assert np.corrcoef(pitch, -ax_body)[0, 1] > 0.8


def _poses(n: int = 5) -> np.ndarray:
    xy = np.column_stack([np.linspace(0, 12, n), np.linspace(-3, 4, n)])
    rpy = np.column_stack([np.full(n, 0.01), np.full(n, -0.02), np.linspace(0, 2, n)])
    return pose_matrix(np.column_stack([xy, np.zeros(n)]), rpy)


def test_flat_ground_nominal_mount_has_no_label_error() -> None:
    T = _poses()
    err = label_errors(RIG.camera, RIG.base_T_camera, RIG.base_T_camera, T, Terrain.flat())
    assert np.all(np.isfinite(err))
    assert err.max() < 1e-6  # within the label stage's projection tolerance (its tests use 0.5 px)


def test_remounted_camera_gives_a_label_error_that_grows_with_the_tilt() -> None:
    T = _poses()
    errs = []
    for deg in (0.25, 1.0):
        true_rig = perturb_mount(RIG, np.random.default_rng(1), pitch_deg=deg, offset_m=0.0)
        errs.append(np.nanmedian(label_errors(RIG.camera, RIG.base_T_camera, true_rig.base_T_camera, T,
                                              Terrain.flat())[:, 0]))
    assert 0 < errs[0] < errs[1]


def _march(origin: np.ndarray, d: np.ndarray, terrain: Terrain, step: float = 0.005) -> np.ndarray | None:
    """Independent ray cast: walk the ray in small steps until it is under the ground, then bisect."""
    prev = 0.0
    for t in np.arange(step, 200.0, step):
        p = origin + t * d
        if p[2] <= terrain.height(p[0], p[1]):
            lo, hi = prev, t
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                q = origin + mid * d
                if q[2] > terrain.height(q[0], q[1]):
                    lo = mid
                else:
                    hi = mid
            return origin + hi * d
        prev = t
    return None


def test_undulating_ground_label_error_matches_a_ray_march() -> None:
    from costmap_data.geometry.rotations import invert_se3

    terrain = Terrain.random(np.random.default_rng(4), rms_m=0.12)
    pose = _poses(1)
    pos, rpy = ride(pose[:, :3, 3].copy(), np.array([[0.01, -0.02, 0.0]]), terrain)
    T = pose_matrix(pos, rpy)
    grid = (8, 6)
    got = label_errors(RIG.camera, RIG.base_T_camera, RIG.base_T_camera, T, terrain, grid=grid)[0]
    assert got[0] > 0.01  # the terrain does move the labels
    # the same statistic from the ray march
    cam = RIG.camera
    gw, gh = grid
    u, v = np.meshgrid((np.arange(gw) + 0.5) * cam.width / gw - 0.5, (np.arange(gh) + 0.5) * cam.height / gh - 0.5)
    rays, ok = cam.unproject(np.stack([u.ravel(), v.ravel()], axis=-1))
    flat = T[0].copy()
    flat[2, 3] = 0.0
    nominal, true = flat @ RIG.base_T_camera, T[0] @ RIG.base_T_camera
    errs_m, errs_px = [], []
    cam_T_map = invert_se3(nominal)
    for ray, px in zip(rays[ok], np.column_stack([u.ravel(), v.ravel()])[ok], strict=True):
        dn = nominal[:3, :3] @ ray
        if dn[2] >= 0:
            continue
        p_lab = nominal[:3, 3] + (-nominal[2, 3] / dn[2]) * dn
        if np.hypot(*(p_lab[:2] - nominal[:2, 3])) >= 15.0:
            continue
        p_true = _march(true[:3, 3], true[:3, :3] @ ray, terrain)
        if p_true is None:
            continue
        errs_m.append(np.hypot(*(p_lab[:2] - p_true[:2])))
        q = cam_T_map[:3, :3] @ np.array([p_true[0], p_true[1], 0.0]) + cam_T_map[:3, 3]
        uv, okp = cam.project(q[None])
        if okp[0]:
            errs_px.append(np.hypot(*(uv[0] - px)))
    want = np.concatenate([np.percentile(errs_m, [50, 90]), np.percentile(errs_px, [50, 90])])
    np.testing.assert_allclose(got, want, rtol=0.01, atol=2e-3)  # stated tolerance: 1 % or 2 mm / 0.002 px


@pytest.mark.slow
def test_harder_synth_records_the_label_error(tmp_path) -> None:
    from costmap_data.sim.synth import SynthConfig, synth
    from costmap_data.sim.truth import read_truth

    cfg = SynthConfig(runs=1, duration_s=2.0, camera_hz=10, image_size=(320, 256), tracks="random",
                      track_lap_range=(50.0, 90.0), workers=1)
    result = synth(tmp_path / "OUT", cfg)
    truth = read_truth(tmp_path / "OUT" / result.runs[0].truth)
    err = truth.camera["label_error_m"]
    assert err.shape == (len(truth.camera["stamp_ns"]), 2)
    assert np.all(np.isfinite(err)) and np.all(err[:, 1] >= err[:, 0]) and err.max() < 2.0
    assert 0.1 <= truth.attrs["survey_error_m"] <= 0.2 or truth.attrs["survey_error_m"] < 0.1
    assert abs(truth.attrs["mount_pitch_error_deg"]) <= 1.0 + 1e-9
    assert np.any(truth.camera["rpy"][:, 1] != 0.0)


def test_harder_world_on_one_survey_changes_mount_and_scenery_per_run() -> None:
    from costmap_data.sim.synth import SynthConfig, build_world

    cfg = SynthConfig(image_size=(320, 256), harder=True, terrain_rms_m=(0.0, 0.0))
    a, b = build_world(cfg, 0), build_world(cfg, 1)
    assert a.track is b.track or np.allclose(a.track.inner, b.track.inner)  # one survey for all runs
    assert not np.allclose(a.geometry.render_rig.base_T_camera, b.geometry.render_rig.base_T_camera)
    assert a.scene.seed != b.scene.seed
    np.testing.assert_array_equal(a.rig.base_T_camera, b.rig.base_T_camera)  # the nominal rig is the same
