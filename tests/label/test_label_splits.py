"""Train / val / test splits by whole units: counts for make demo (4 runs) and make reproduce (6), no unit in two."""

from __future__ import annotations

import pytest

from costmap_data.label.config import LabelConfig, SplitBy
from costmap_data.label.manifest import assign_split, split_counts


@pytest.mark.parametrize(("units", "expected"), [(1, (1, 0, 0)), (2, (1, 0, 1)), (3, (1, 1, 1)), (4, (2, 1, 1)),
                                                 (6, (4, 1, 1)), (10, (6, 2, 2))])
def test_default_fractions_give_every_split_a_unit_when_there_are_three(units: int, expected: tuple) -> None:
    assert split_counts(units, 0.2, 0.2) == expected


def test_zero_fractions_and_the_train_split_is_never_emptied() -> None:
    assert split_counts(5, 0.0, 0.2) == (4, 0, 1)
    assert split_counts(5, 0.2, 0.0) == (4, 1, 0)
    assert split_counts(3, 0.6, 0.3) == (1, 1, 1)  # rounding would take all three: train keeps one


@pytest.mark.parametrize("n_runs", [4, 6])
def test_runs_split_into_three_disjoint_non_empty_sets(n_runs: int) -> None:
    runs = {f"run-{k}": None for k in range(n_runs)}
    split = assign_split(runs, LabelConfig())
    groups = {s: {r for r, v in split.items() if v == s} for s in ("train", "val", "test")}
    assert set(split) == set(runs) and all(groups.values())
    assert sum(len(g) for g in groups.values()) == n_runs
    # Deterministic for a seed; the test units are those the old train/test split held out with the same seed.
    assert assign_split(runs, LabelConfig()) == split
    assert groups["test"] == {r for r, v in assign_split(runs, LabelConfig(val_fraction=0)).items() if v == "test"}


def test_split_by_day_keeps_a_day_together() -> None:
    runs = {"a1": "2017-01-01", "a2": "2017-01-01", "b": "2017-01-02", "c": "2017-01-03", "d": "2017-01-04"}
    split = assign_split(runs, LabelConfig(split_by=SplitBy.day))
    assert split["a1"] == split["a2"]
    assert {"train", "val", "test"} <= set(split.values())


def test_fractions_must_leave_a_train_share() -> None:
    with pytest.raises(ValueError, match="must be below 1"):
        LabelConfig(val_fraction=0.5, test_fraction=0.5)


@pytest.mark.parametrize("speeds", [("6.2", "7.4", "3.4", "7.5"), ("5.1", "6.0", "4.2", "7.3", "3.9", "6.6")])
def test_demo_and_reproduce_runs_train_on_both_directions(speeds: tuple[str, ...]) -> None:
    """synth alternates ccw/cw runs; with the default seed the train split keeps both (a clockwise-only train split
    scored 0.660 on the ccw test run, below the 0.746 constant)."""
    runs = {f"run-{k:03d}-{'ccw' if k % 2 == 0 else 'cw'}-{v}mps": None for k, v in enumerate(speeds)}
    split = assign_split(runs, LabelConfig())
    train = [r for r, s in split.items() if s == "train"]
    assert any("-ccw-" in r for r in train) and any("-cw-" in r for r in train)
    assert [r for r, s in split.items() if s == "test"] == ["run-002-ccw-3.4mps" if len(runs) == 4 else
                                                           "run-003-cw-7.3mps"]
