"""The geometric top-down network's ground warp: grid conventions, projection, the model, training, loading."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from costmap_data.errors import ConfigError
from costmap_data.geometry.homography import apply_homography, img_H_base
from costmap_data.geometry.rig import default_rig
from costmap_data.train.ground import GroundWarp
from costmap_data.train.models import NetConfig, build_model, count_flops, count_params, net_config


def _warp(distortion: bool = False, size: tuple[int, int] = (640, 512)) -> GroundWarp:
    rig = default_rig().scaled(*size)
    d = tuple(float(v) for v in rig.camera.D) if distortion else ()
    return GroundWarp(image_size=size, camera_K=tuple(map(tuple, rig.camera.K.tolist())), camera_D=d,
                      base_T_camera=tuple(map(tuple, rig.base_T_camera.tolist())), td_size=(160, 128),
                      td_resolution=0.1)


def test_native_cell_centres_are_the_centres_of_their_4x4_fine_blocks() -> None:
    pts = _warp().native_points(4)
    assert pts.shape == (32, 40, 2)
    # fine pixel (r, c) lies at x = (127 - r) * 0.1, y = (79.5 - c) * 0.1; native (0, 0) = fine (1.5, 1.5)
    np.testing.assert_allclose(pts[0, 0], [(127 - 1.5) * 0.1, (79.5 - 1.5) * 0.1], atol=1e-12)
    np.testing.assert_allclose(pts[31, 39], [(127 - 125.5) * 0.1, (79.5 - 157.5) * 0.1], atol=1e-12)


def test_grid_matches_the_flat_ground_homography_without_distortion() -> None:
    warp = _warp()
    grid, seen = warp.sample_grid(4)
    H = img_H_base(np.asarray(warp.camera_K), np.linalg.inv(np.asarray(warp.base_T_camera)))
    uv, ok = apply_homography(H, warp.native_points(4).reshape(-1, 2))
    expect = (uv + 0.5) / np.array([640, 512]) * 2 - 1
    s = seen.ravel()
    assert 0.3 < s.mean() < 0.9 and ok[s].all()
    np.testing.assert_allclose(grid.reshape(-1, 2)[s], expect[s], atol=1e-5)
    inside = ok & (uv[:, 0] > 0) & (uv[:, 0] < 639) & (uv[:, 1] > 0) & (uv[:, 1] < 511)
    assert s[inside].all()  # every cell projecting inside the image is seen
    assert (grid.reshape(-1, 2)[~s] == -2.0).all()


def test_grid_sample_reads_the_feature_pixel_that_sees_each_cell() -> None:
    """A linear ramp of full-image u (and v) on the 1/4-size feature map samples back each cell's exact u (v)."""
    warp = _warp(distortion=True)
    grid, seen = warp.sample_grid(4)
    fw, fh = 160, 128  # the stem's output for a 640x512 image
    u = (np.arange(fw) * 4 + 1.5)[None, :].repeat(fh, 0)  # feature pixel centres in full-image pixels
    v = (np.arange(fh) * 4 + 1.5)[:, None].repeat(fw, 1)
    feat = torch.from_numpy(np.stack([u, v]).astype(np.float32))[None]
    out = torch.nn.functional.grid_sample(feat, torch.from_numpy(grid)[None], align_corners=False)[0].numpy()
    cam = warp.camera()
    pts = warp.native_points(4).reshape(-1, 2)
    ground = np.c_[pts, np.zeros(len(pts))]
    T = np.linalg.inv(np.asarray(warp.base_T_camera))
    uv, _ = cam.project(ground @ T[:3, :3].T + T[:3, 3])
    inner = seen.ravel() & (uv[:, 0] > 2) & (uv[:, 0] < 637) & (uv[:, 1] > 2) & (uv[:, 1] < 509)
    assert inner.sum() > 500
    np.testing.assert_allclose(out[0].ravel()[inner], uv[inner, 0], atol=1e-2)
    np.testing.assert_allclose(out[1].ravel()[inner], uv[inner, 1], atol=1e-2)
    assert (out[:, ~seen] == 0).all()


def test_cells_behind_the_camera_or_outside_the_image_are_unseen() -> None:
    _, seen = _warp().sample_grid(4)
    assert not seen[-1].any()  # the bottom native row (0.15 m ahead) is below the camera's view
    assert seen[0, 15:25].all()  # 12.6 m straight ahead is in view
    assert not seen[-8, 0] and not seen[-8, -1]  # 3 m ahead, 7.8 m to the side: outside the field of view


def _ground_net() -> NetConfig:
    base = net_config("demo", "topdown")
    return base.model_copy(update={"ground": _warp(distortion=True)})


def test_ground_network_maps_input_to_the_160x128_target_and_counts_its_extra_channels() -> None:
    cfg = NetConfig.model_validate(_ground_net().model_dump(mode="json"))  # survives the checkpoint's JSON
    assert cfg == _ground_net()
    torch.manual_seed(0)
    model = build_model(cfg)
    y = model(torch.randn(2, 3, 128, 160))
    assert y.shape == (2, 1, 128, 160)
    assert count_params(cfg) == sum(p.numel() for p in model.parameters())
    assert count_params(cfg) - count_params(net_config("demo", "topdown")) == 3 * 48 * 9
    assert count_flops(cfg) > count_flops(net_config("demo", "topdown"))
    assert "ground_grid" not in model.state_dict()  # rebuilt from the config, never loaded from a file


def test_ground_warp_is_refused_for_a_grid_other_than_the_output() -> None:
    warp = _warp().model_copy(update={"td_size": (80, 64)})
    with pytest.raises(ValueError, match="must equal output_size"):
        NetConfig.model_validate({**net_config("demo", "topdown").model_dump(), "ground": warp.model_dump()})


def test_a_shard_without_calibration_gives_a_config_error() -> None:
    from costmap_data.label.dataset import LabeledAttrs

    attrs = LabeledAttrs.from_attrs({"run": "r1", "input_size": [640, 512], "output_size": [160, 128]}, path=None)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="records no camera calibration"):
        GroundWarp.from_attrs(attrs)
