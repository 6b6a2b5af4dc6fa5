"""Real cross-check (issue 6): labels built from AutoRally's Marietta survey reproduce AutoRally's own cost map.

The top-down targets are built from ``marietta/track_boundaries.npz`` (rasterised by :func:`load_survey`) for poses
along the surveyed centreline in both directions, and compared at each target pixel's map point with AutoRally's
``track_data.txt`` (a cost map made by AutoRally from the same survey), clipped like the targets at 1 (white).
Tolerances are those of the track module's cross-check: on-track agreement >= 98 %, mean |difference| <= 0.1.
Skips when ``../shared/real`` is absent.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from costmap_data.geometry.rig import default_rig
from costmap_data.geometry.rotations import pose_matrix
from costmap_data.label.config import LabelConfig
from costmap_data.label.masks import score_mask
from costmap_data.label.targets import WHITE, TargetBuilder
from costmap_data.track import CostMap, load_survey

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"
MARIETTA = REAL / "autorally" / "marietta"


@pytest.fixture(scope="module")
def marietta(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    for name in ("track_boundaries.npz", "track_data.txt"):
        if not (MARIETTA / name).is_file():
            pytest.skip(f"../shared/real not present: {MARIETTA / name} is missing")
    tmp = tmp_path_factory.mktemp("marietta")
    return (Path(shutil.copy(MARIETTA / "track_boundaries.npz", tmp)),
            Path(shutil.copy(MARIETTA / "track_data.txt", tmp)))


def test_topdown_labels_from_the_survey_reproduce_track_data_txt(marietta: tuple[Path, Path]) -> None:
    boundaries, txt = marietta
    survey = load_survey(boundaries)
    assert survey.track is not None
    ref = CostMap.from_track_data_txt(txt)
    builder = TargetBuilder(default_rig(), survey.costmap, LabelConfig())
    base = builder.grid.base_points()  # (H, W, 2) x forward, y left
    centre = survey.track.centerline(0.1)
    d = np.roll(centre, -5, axis=0) - np.roll(centre, 5, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    (x_lo, x_hi), (y_lo, y_hi) = ref.x_bounds, ref.y_bounds
    rows = []
    for j, i in enumerate(range(0, len(centre), len(centre) // 16)):
        yaw = heading[i] + np.pi * (j % 2)  # both directions of travel
        pose = pose_matrix([*centre[i], 0.0], [0.0, 0.0, yaw])
        target, known = builder.topdown(pose)
        c, s = np.cos(yaw), np.sin(yaw)
        x = pose[0, 3] + c * base[..., 0] - s * base[..., 1]
        y = pose[1, 3] + s * base[..., 0] + c * base[..., 1]
        inside = (x > x_lo) & (x < x_hi) & (y > y_lo) & (y < y_hi) & known.astype(bool)
        want = np.minimum(ref.sample(x, y), WHITE)
        on_mine = score_mask(target, known).astype(bool) & inside
        on_ref = (want < 1.0) & inside
        both = on_mine & on_ref
        assert on_ref.sum() > 2000, f"pose {i}: too little track in view ({on_ref.sum()} px)"
        rows.append({
            "pose": i,
            "agree": float((on_mine == on_ref)[inside].mean()),  # every in-bounds pixel, as the track module
            "recall": float(both.sum() / on_ref.sum()),  # AutoRally's track pixels that are track in the label
            "precision": float(both.sum() / on_mine.sum()),
            "iou": float(both.sum() / (on_mine | on_ref).sum()),
            "mae": float(np.abs(target - want)[both].mean()),
            "bias": float((target - want)[both].mean()),
            "n": int(on_ref.sum()),
        })
    w = np.array([r["n"] for r in rows], float)

    def avg(key: str) -> float:
        return float(np.average([r[key] for r in rows], weights=w))

    def worst(key: str, f: Any = min) -> float:
        return float(f(r[key] for r in rows))

    print(f"\n[label/real] Marietta top-down targets, {len(rows)} poses, {int(w.sum())} on-track pixels of "
          f"track_data.txt: on-track recall {avg('recall'):.4f} (min {worst('recall'):.4f}), precision "
          f"{avg('precision'):.4f}, IoU {avg('iou'):.4f}, all-pixel agreement {avg('agree'):.4f} (min "
          f"{worst('agree'):.4f}); on-track mean |difference| {avg('mae'):.4f} (max {worst('mae', max):.4f}), "
          f"mean signed difference {avg('bias'):+.4f}")
    # measured: recall 0.989 (min 0.982), precision 0.968 (the label's track covers ~2 % more pixels than
    # AutoRally's, ~2-3 cm per side of a 2.5 m track), IoU 0.957, all-pixel 0.992, mean |difference| 0.058
    # (max 0.068), signed -0.005
    assert avg("recall") >= 0.98 and worst("recall") >= 0.97, rows
    assert avg("agree") >= 0.98 and worst("agree") >= 0.98, rows
    assert avg("iou") >= 0.9, rows
    assert avg("mae") <= 0.1 and worst("mae", max) <= 0.15, rows
