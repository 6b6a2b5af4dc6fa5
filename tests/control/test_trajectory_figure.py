"""trajectory.png: laps told apart, a start marker and a title that names the map (not "truth (truth)")."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np

from costmap_data.control.drive import Lap
from costmap_data.control.table import _trajectory_title, plot_trajectory
from costmap_data.track import builtin_track


def test_title_names_the_map() -> None:
    s = {"costmap": "truth", "target": "truth", "direction": "ccw", "target_speed": 6.0, "laps_completed": 2,
         "laps_attempted": 2, "avg_lap_s": 12.86}
    assert _trajectory_title(s) == "ground-truth cost map, ccw, target 6.0 m/s: 2/2 laps, mean lap 12.86 s"
    s.update(costmap="model", target="imageplane", laps_completed=0, avg_lap_s=None)
    assert _trajectory_title(s) == "image-plane map (model), ccw, target 6.0 m/s: 0/2 laps: no lap completed"


def test_plot_with_two_laps(tmp_path: Path) -> None:
    track = builtin_track()
    centre = track.centerline(0.5)
    traj = np.column_stack([np.vstack([centre, centre]), np.full(2 * len(centre), 5.0)])
    laps = [Lap(1, 13.1, 6.0, 0.0, 0.2, ""), Lap(2, 0.0, 5.0, 0.0, 0.9, "left_track")]
    result = SimpleNamespace(trajectory=traj, laps=laps, lap_ends=[len(centre), 2 * len(centre)],
                             failures_xy=[tuple(centre[-1])], summary={"costmap": "truth", "target": "truth"})
    path = plot_trajectory(tmp_path / "t.png", result, track)
    img = cv2.imread(str(path))
    assert img.shape[1] > 1.8 * img.shape[0]  # two panels: laps and speed
