"""One survey per run: ``synth --tracks random`` writes ``OUT/survey/<run>/`` for every run, and ``sync`` and
``label`` take either that folder (each run gets its own survey) or one survey file/folder for all runs.

A *folder of per-run surveys* is a folder without a survey of its own (no ``track.geojson``, no ``costmap.npz``,
no single ``*.geojson``) whose sub-folders are surveys, named after the runs (``<run>/track.geojson``), or which
holds ``<run>.geojson`` files. A run missing from such a folder is an error naming the folder and the run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from costmap_data.track.errors import TrackFileError
from costmap_data.track.survey import SURVEY_COSTMAP, SURVEY_GEOJSON, Survey, load_survey


def is_per_run_folder(path: Path | None) -> bool:
    """Whether ``path`` is a folder of per-run surveys (see the module docstring)."""
    if path is None or not Path(path).is_dir():
        return False
    p = Path(path)
    if (p / SURVEY_GEOJSON).is_file() or (p / SURVEY_COSTMAP).is_file():
        return False
    if any(d.is_dir() and (d / SURVEY_GEOJSON).is_file() for d in p.iterdir()):
        return True
    return len(list(p.glob("*.geojson"))) > 1


def run_survey_path(path: Path | None, run: str) -> Path | None:
    """The survey of ``run``: ``path/<run>/`` or ``path/<run>.geojson`` in a per-run folder, else ``path``."""
    if not is_per_run_folder(path):
        return path
    assert path is not None
    p = Path(path)
    for candidate in (p / run, p / f"{run}.geojson"):
        if candidate.exists():
            return candidate
    raise TrackFileError(f"this folder of per-run surveys holds no survey for run {run!r}", path=p,
                         hint=f"expected {p / run}/{SURVEY_GEOJSON} (as synth --tracks random writes it)")


class RunSurveys:
    """The survey of each run, loaded when first asked for and kept (one survey for all runs: loaded once).

    Pickles without the loaded per-run surveys (workers load the ones they label).
    """

    def __init__(self, path: Path | None, **load_kwargs: Any) -> None:
        self.path = None if path is None else Path(path)
        self.per_run = is_per_run_folder(self.path)
        self._kwargs = load_kwargs
        self._loaded: dict[Path | None, Survey] = {}
        if not self.per_run:
            self._loaded[self.path] = load_survey(self.path, **load_kwargs)

    def path_for(self, run: str) -> Path | None:
        """The survey file or folder of ``run`` (``None``: the built-in survey)."""
        return run_survey_path(self.path, run) if self.per_run else self.path

    def for_run(self, run: str) -> Survey:
        """The survey of ``run``."""
        key = self.path_for(run)
        if key not in self._loaded:
            self._loaded[key] = load_survey(key, **self._kwargs)
        return self._loaded[key]

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        if self.per_run:
            state["_loaded"] = {}
        return state


def survey_of(surveys: Any, run: str) -> Any:
    """``surveys.for_run(run)`` for a :class:`RunSurveys`, else ``surveys`` itself (one survey object)."""
    return surveys.for_run(run) if isinstance(surveys, RunSurveys) else surveys
