"""The world of a ``synth`` config: track, cost map, rig, scenery and the renderer built once per process.

With ``tracks: random`` each run has its own world (its procedural track, scenery and, for harder worlds, its
camera mount, as-built edges and terrain); otherwise all runs share one. :func:`build_world` caches them per
process. Split out of :mod:`costmap_data.sim.synth`, which re-exports these names.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from costmap_data.errors import ConfigError

if TYPE_CHECKING:
    from costmap_data.sim.config import SynthConfig


@dataclass
class World:
    """Everything the runs share: track, cost map, rig, the renderer's world, the datum, the survey."""

    track: Any
    costmap: Any
    rig: Any
    scene: Any
    datum: Any
    survey: Any = None
    visible: Any = None
    """``(track, costmap)`` the renderer draws when it differs from the survey (survey error), else None."""
    geometry: Any = None
    """:class:`costmap_data.sim.harder.HarderGeometry` of a harder world (true mount, terrain, ...), else None."""
    _renderer: Any = None

    def renderer(self) -> Any:
        """The camera renderer of this world (built once: rays, ground albedo pyramid)."""
        if self._renderer is None:
            from costmap_data.sim.render import Renderer

            track, costmap = self.visible if self.visible is not None else (self.track, self.costmap)
            g = self.geometry
            self._renderer = Renderer(self.rig if g is None else g.render_rig, track, costmap, self.scene,
                                      terrain=None if g is None else g.terrain)
        return self._renderer


_WORLDS: dict[tuple[Any, ...], World] = {}
"""Worlds built in this process, by what decides them (the survey file's identity included)."""
_SURVEYS: dict[tuple[Any, ...], Any] = {}
"""Surveys (track + rasterised cost map) loaded in this process."""
_CACHE_SIZE = 3


def _survey_key(config: SynthConfig) -> tuple[Any, ...]:
    track: tuple[Any, ...] = ()
    if config.track is not None:
        p = Path(config.track)
        st = p.stat()
        track = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    return (track, config.costmap_pixels_per_meter, config.costmap_margin_m)


def _cached(cache: dict[tuple[Any, ...], Any], key: tuple[Any, ...], make: Callable[[], Any]) -> Any:
    if key not in cache:
        if len(cache) >= _CACHE_SIZE:
            cache.pop(next(iter(cache)))
        cache[key] = make()
    return cache[key]


def build_world(config: SynthConfig, index: int | None = None) -> World:
    """The world of ``config`` (of run ``index`` with random tracks), built once per process and then reused
    (it is never modified)."""
    if config.per_run_worlds and index is None:
        raise ConfigError("with tracks: random or a harder world every run has its own world: pass the run index")
    run_key = (index, config.track_lap_range, config.track_width_range, config.harder_world,
               config.terrain_rms_m) if config.per_run_worlds else ()
    key = (*_survey_key(config), config.seed, config.image_size, *run_key)
    world: World = _cached(_WORLDS, key, lambda: _build_world(config, index))
    return world


def _random_survey(config: SynthConfig, index: int) -> Any:
    from costmap_data.geometry.geodesy import MARIETTA_DATUM
    from costmap_data.track import Survey, rasterize_track
    from costmap_data.track.procedural import TrackSpec, track_for_run

    spec = TrackSpec(lap_range=config.track_lap_range, width_range=config.track_width_range)
    track = track_for_run(config.seed, index, spec).track
    costmap = rasterize_track(track, config.costmap_pixels_per_meter, config.costmap_margin_m)
    return Survey(track, costmap, MARIETTA_DATUM, f"procedural:{track.name}")


def scene_seed(seed: int, index: int | None) -> int:
    """The scenery seed: ``seed`` itself for one shared world, a per-run seed with random tracks."""
    if index is None:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), int(index), 0x5CE9E]).generate_state(1)[0])


def _build_world(config: SynthConfig, index: int | None = None) -> World:
    """Load (or build) the survey (track + cost map), set up the rig and the renderer's scenery."""
    from costmap_data.geometry.geodesy import MARIETTA_DATUM
    from costmap_data.geometry.rig import default_rig
    from costmap_data.sim.render import World as Scene
    from costmap_data.track import load_survey

    if config.random_tracks:
        assert index is not None
        survey = _random_survey(config, index)
    else:
        survey = _cached(_SURVEYS, _survey_key(config), lambda: load_survey(
            config.track, pixels_per_meter=config.costmap_pixels_per_meter, margin=config.costmap_margin_m))
    if survey.track is None:
        raise ConfigError(
            "this survey is a cost map without boundaries: synth needs the track's boundaries to drive on",
            path=config.track, hint="pass track_boundaries.npz or a GeoJSON survey with inner and outer boundaries",
        )
    datum = survey.datum or survey.track.datum or MARIETTA_DATUM
    rig = default_rig()
    w, h = config.image_size
    if (rig.camera.width, rig.camera.height) != (w, h):
        rig = rig.scaled(w, h)
    scene = Scene.generate(survey.track, scene_seed(config.seed, index if config.per_run_worlds else None),
                           varied=config.harder_world)
    world = World(track=survey.track, costmap=survey.costmap, rig=rig, scene=scene, datum=datum, survey=survey)
    if config.harder_world:
        from costmap_data.sim.config import _HARDER, _run_rng
        from costmap_data.sim.harder import draw_geometry
        from costmap_data.track import rasterize_track

        g = draw_geometry(rig, survey.track, _run_rng(config.seed, index or 0, _HARDER, 1),
                          terrain_rms_m=config.terrain_rms_m)
        cm = rasterize_track(g.visible_track, config.costmap_pixels_per_meter, config.costmap_margin_m)
        world.geometry, world.visible = g, (g.visible_track, cm)
    return world


def write_survey_and_rig(out: Path, world: World, survey: bool = True) -> list[Path]:
    """``survey/track.geojson``, ``survey/costmap.npz`` (unless not ``survey``), ``rig/camera.yaml``,
    ``rig/extrinsics.yaml``."""
    from costmap_data.geometry.camera import save_camera_info_yaml
    from costmap_data.geometry.rig import save_extrinsics

    written = write_run_survey(out / "survey", world) if survey else []
    rig = [out / "rig" / "camera.yaml", out / "rig" / "extrinsics.yaml"]
    save_camera_info_yaml(world.rig.camera, rig[0])
    save_extrinsics(world.rig, rig[1])
    return [*written, *rig]


def write_run_survey(folder: Path, world: World) -> list[Path]:
    """The world's survey (``track.geojson`` + ``costmap.npz``) into ``folder``."""
    from dataclasses import replace

    from costmap_data.track import write_survey

    return list(write_survey(replace(world.survey, datum=world.datum), folder).values())


