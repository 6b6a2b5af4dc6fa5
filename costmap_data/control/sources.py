"""Where the closed loop's cost maps come from: one interface, a truth-map source and body-frame map sources.

A :class:`MapSource` is told about every camera frame (:meth:`MapSource.on_camera`), hands MPPI the newest map
that has *arrived* by time ``t`` (:meth:`MapSource.sampler`) and the state MPPI plans from in that map's frame
(:meth:`MapSource.controller_state`).

- :class:`TruthMapSource`: the survey's cost map in ``map``, with the (noisy) global position, as AutoRally with GPS.
- :class:`NetworkMapSource`: a trained network's maps. The frame is rendered at the camera's logged size,
  JPEG-encoded at the synth quality and decoded by the training decode path
  (:meth:`costmap_data.inference.Predictor.predict_encoded`), i.e. the same pixels as training. Top-down maps are
  used in the body frame; image-plane maps are projected to the ground through the frame's homography, with the
  projection's coverage as the map's *known* mask (unknown is not off-track, see
  :class:`costmap_data.control.costs.BodyFrameCostSampler`).
- :class:`OracleMapSource`: the truth label rendered in either representation every frame (``oracle-topdown``,
  ``oracle-imageplane``): what a representation can give, separated from what a network learned.

Latency: a body-frame map becomes usable ``latency_s`` after its frame was taken (the inference time measured on
this machine at start-up, or a configured value). The controller never sees the absolute position with a
body-frame map: its pose is the dead-reckoned odometry (integrated from the noisy velocity and yaw-rate estimate)
relative to the odometry pose at the map's capture time, i.e. forward-propagated over the map's age, as the paper
does.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from costmap_data.control.costs import BodyFrameCostSampler, CostMapSampler, MapCostSampler

if TYPE_CHECKING:
    from costmap_data.geometry.reproject import Reprojector
    from costmap_data.geometry.topdown import TopdownGrid
    from costmap_data.inference import Predictor
    from costmap_data.sim.render import Appearance
    from costmap_data.sim.world import World


@dataclass
class Frame:
    """One camera frame: capture time, the true state, the estimated roll and the odometry pose at capture."""

    t: float
    true_state: np.ndarray
    est_roll: float
    odom: np.ndarray
    """(x, y, yaw) dead-reckoned from the state estimate."""


class MapSource(Protocol):
    """The interface the drive loop uses (see the module docstring)."""

    name: str
    latency_s: float

    def on_camera(self, frame: Frame, appearance: Appearance, rng: np.random.Generator) -> None: ...

    def sampler(self, t: float) -> CostMapSampler: ...

    def controller_state(self, true_state: np.ndarray, est: np.ndarray, odom: np.ndarray,
                         rng: np.random.Generator) -> np.ndarray: ...

    def reset(self) -> None: ...


class TruthMapSource:
    """The survey's cost map in ``map`` and the GPS-like global position (std ``position_noise`` m)."""

    name = "truth"
    latency_s = 0.0

    def __init__(self, world: World, position_noise: float, device: str) -> None:
        self._sampler = MapCostSampler.from_costmap(world.costmap, device=device)
        self.position_noise = float(position_noise)

    def on_camera(self, frame: Frame, appearance: Appearance, rng: np.random.Generator) -> None:
        return None

    def sampler(self, t: float) -> CostMapSampler:
        return self._sampler

    def controller_state(self, true_state: np.ndarray, est: np.ndarray, odom: np.ndarray,
                         rng: np.random.Generator) -> np.ndarray:
        xy = true_state[:2] + rng.normal(0.0, self.position_noise, 2)
        return np.concatenate([xy, [true_state[2]], est])

    def reset(self) -> None:
        return None


class BodyFrameMapSource:
    """Maps in the body frame of their capture pose, arriving ``latency_s`` after capture (subclasses make them)."""

    name = "body"

    def __init__(self, grid: TopdownGrid, every: int, latency_s: float, device: str) -> None:
        self.grid = grid
        self.every = max(int(every), 1)
        self.latency_s = float(latency_s)
        self.device = device
        self.frames = 0
        self.maps = 0
        self._pending: deque[tuple[float, BodyFrameCostSampler, np.ndarray]] = deque()
        self._current: tuple[BodyFrameCostSampler, np.ndarray] | None = None
        blank = np.ones((grid.height, grid.width), np.float32)
        self._blind = BodyFrameCostSampler(blank, (0.0, 0.0, 0.0), grid.resolution, device=device,
                                           known=np.zeros_like(blank, dtype=bool))

    def make_map(self, frame: Frame, appearance: Appearance, rng: np.random.Generator) -> tuple[np.ndarray, Any]:
        """(top-down map (H, W), known mask (H, W) bool or None for all known) of one frame."""
        raise NotImplementedError

    def on_camera(self, frame: Frame, appearance: Appearance, rng: np.random.Generator) -> None:
        self.frames += 1
        if (self.frames - 1) % self.every:
            return
        image, known = self.make_map(frame, appearance, rng)
        sampler = BodyFrameCostSampler(image, (0.0, 0.0, 0.0), self.grid.resolution, device=self.device,
                                       known=known)
        self._pending.append((frame.t + self.latency_s, sampler, np.array(frame.odom, dtype=np.float64)))
        self.maps += 1

    def _arrived(self, t: float) -> None:
        while self._pending and self._pending[0][0] <= t + 1e-9:
            _, sampler, odom = self._pending.popleft()
            self._current = (sampler, odom)

    def sampler(self, t: float) -> CostMapSampler:
        self._arrived(t)
        return self._blind if self._current is None else self._current[0]

    def controller_state(self, true_state: np.ndarray, est: np.ndarray, odom: np.ndarray,
                         rng: np.random.Generator) -> np.ndarray:
        """The odometry pose relative to the current map's capture pose, then the estimate."""
        if self._current is None:
            return np.concatenate([np.zeros(3), est])
        x0, y0, yaw0 = self._current[1]
        c, s = np.cos(yaw0), np.sin(yaw0)
        dx, dy = odom[0] - x0, odom[1] - y0
        local = np.array([c * dx + s * dy, -s * dx + c * dy, odom[2] - yaw0])
        return np.concatenate([local, est])

    def reset(self) -> None:
        """After the car was put back: maps taken before are in a frame the odometry no longer relates to."""
        self._pending.clear()
        self._current = None
        self.frames = 0


def _imageplane_projector(world: World, output_size: tuple[int, int],
                          grid: TopdownGrid) -> tuple[Reprojector, np.ndarray, np.ndarray]:
    from costmap_data.geometry.reproject import Reprojector

    cam = world.rig.camera.scaled(*output_size)
    return Reprojector(grid, cam.K, cam.D, output_size, (grid.width, grid.height)), cam.K, world.rig.base_T_camera


def _project(reprojector: Reprojector, K: np.ndarray, base_T_camera: np.ndarray, imageplane: np.ndarray,
             est_roll: float) -> tuple[np.ndarray, np.ndarray]:
    """An image-plane map on the ground in the frame where it was taken (absolute position is not used)."""
    from costmap_data.geometry.homography import img_H_map
    from costmap_data.geometry.rotations import invert_se3, pose_matrix

    local_T_base = pose_matrix(np.zeros(3), np.array([est_roll, 0.0, 0.0]))
    h = img_H_map(K, invert_se3(local_T_base @ base_T_camera))
    out, covered = reprojector.project(imageplane, h, local_T_base)
    return out, covered


def _pose(state: np.ndarray) -> np.ndarray:
    from costmap_data.geometry.rotations import pose_matrix

    x, y, yaw, roll = state[:4]
    return pose_matrix(np.array([x, y, 0.0]), np.array([roll, 0.0, yaw]))


class NetworkMapSource(BodyFrameMapSource):
    """A trained network's maps from frames rendered, JPEG-encoded and decoded as in training."""

    def __init__(self, world: World, predictor: Predictor, *, every: int, latency_s: float | None,
                 camera_size: tuple[int, int], jpeg_quality: int, device: str) -> None:
        from costmap_data.geometry.topdown import TopdownGrid
        from costmap_data.sim.render import Renderer

        grid = TopdownGrid()
        super().__init__(grid, every, 0.0, device)
        self.name = predictor.target
        self.predictor = predictor
        self.jpeg_quality = int(jpeg_quality)
        self.camera_size = camera_size
        self.track = world.track
        self.renderer = Renderer(world.rig, world.track, world.costmap, world.scene, image_size=camera_size)
        if predictor.target == "imageplane":
            self.projector = _imageplane_projector(world, predictor.output_size, grid)
        self.inference_s: list[float] = []
        self.latency_s = self.measure_latency() if latency_s is None else float(latency_s)

    def encode(self, frame_state: np.ndarray, appearance: Appearance, rng: np.random.Generator) -> bytes:
        from costmap_data.sim.bagwriter import encode_jpeg

        return encode_jpeg(self.renderer.render(_pose(frame_state), appearance, rng), self.jpeg_quality)

    def infer(self, encoded: bytes, est_roll: float) -> tuple[np.ndarray, np.ndarray | None]:
        """Decode as training does, predict, and project an image-plane map: (map, known)."""
        pred = self.predictor.predict_encoded([np.frombuffer(encoded, np.uint8)])[0]
        if self.predictor.target != "imageplane":
            return pred, None
        return _project(*self.projector, pred, est_roll)

    def measure_latency(self, repeats: int = 5) -> float:
        """Median wall time of decode + inference (+ projection) of one frame on this machine (s)."""
        from costmap_data.sim.render import Appearance

        track = self.track
        point, heading = track.point_at(np.array([0.0]))[0], float(track.heading_at(np.array([0.0]))[0])
        state = np.array([point[0], point[1], heading, 0.0, 0.0, 0.0, 0.0])
        appearance = Appearance.sample(np.random.default_rng(0))
        encoded = self.encode(state, appearance, np.random.default_rng(0))
        times = []
        for _ in range(repeats + 1):
            t0 = time.perf_counter()
            self.infer(encoded, 0.0)
            times.append(time.perf_counter() - t0)
        return float(np.median(times[1:]))

    def make_map(self, frame: Frame, appearance: Appearance, rng: np.random.Generator) -> tuple[np.ndarray, Any]:
        encoded = self.encode(frame.true_state, appearance, rng)
        t0 = time.perf_counter()
        out = self.infer(encoded, frame.est_roll)
        self.inference_s.append(time.perf_counter() - t0)
        return out


class OracleMapSource(BodyFrameMapSource):
    """The truth label in the top-down or the image-plane representation, every frame."""

    def __init__(self, world: World, representation: str, *, every: int, latency_s: float, device: str) -> None:
        from costmap_data.geometry.topdown import TopdownGrid
        from costmap_data.label.config import LabelConfig
        from costmap_data.label.targets import TargetBuilder

        grid = TopdownGrid()
        super().__init__(grid, every, latency_s, device)
        self.name = f"oracle-{representation}"
        self.representation = representation
        config = LabelConfig.model_validate({})
        self.builder = TargetBuilder(world.rig, world.costmap, config)
        if representation == "imageplane":
            self.projector = _imageplane_projector(world, config.output_size, grid)

    def make_map(self, frame: Frame, appearance: Appearance, rng: np.random.Generator) -> tuple[np.ndarray, Any]:
        pose = _pose(frame.true_state)
        if self.representation == "topdown":
            image, known = self.builder.topdown(pose)
            return image, known.astype(bool)
        image, _ = self.builder.imageplane(pose)
        return _project(*self.projector, image, frame.est_roll)
