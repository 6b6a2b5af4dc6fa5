"""The model MPPI plans with, which is not the plant: the plant stays the simulator's dynamic bicycle.

``--controller-model``:

- ``nn`` (default): a 6-32-32-4 tanh network of AutoRally's shape and file format, fitted by the project to logged
  synthetic driving (:mod:`costmap_data.control.fit`, ``costmap-data fit-dynamics``), as the paper's controller
  used a network learned from the real car's logs. Without ``--dynamics-model`` the network shipped in
  ``costmap_data/data/synth_nnet.npz`` is used (how it was made: ``costmap_data/data/synth_nnet.json``).
  AutoRally's real-car file loads the same way (``--dynamics-model .../autorally_nnet_09_12_2018.npz``).
- ``bicycle-mismatch``: the bicycle with friction, cornering stiffness, mass and steering gain each off by a
  seeded factor of ±10-20 % (:func:`mismatched_params`).
- ``bicycle-nominal``: the plant's own model and parameters (a reference: a controller never has this).
"""

from __future__ import annotations

import dataclasses
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import ControlError
from costmap_data.sim.vehicle import VehicleParams

SHIPPED_NNET = Path(__file__).resolve().parents[1] / "data" / "synth_nnet.npz"
"""The network ``fit-dynamics`` fitted to the project's synthetic driving (see its .json beside it)."""

MISMATCH_FIELDS = ("mu", "tyre_b", "mass", "max_steer_rad")
"""Friction, cornering stiffness (Pacejka B), mass and steering gain: the parameters bicycle-mismatch perturbs."""


class ControllerModel(str, Enum):
    """Which dynamics model MPPI plans with."""

    nn = "nn"
    bicycle_mismatch = "bicycle-mismatch"
    bicycle_nominal = "bicycle-nominal"


def mismatched_params(seed: int, plant: VehicleParams | None = None, low: float = 0.10,
                      high: float = 0.20) -> tuple[VehicleParams, dict[str, float]]:
    """The plant's parameters with each of :data:`MISMATCH_FIELDS` scaled by ``1 ± U(low, high)`` (random sign).

    Returns the parameters and the factors applied; the same seed gives the same mismatch.
    """
    plant = plant or VehicleParams()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x3A7C]))
    factors = {}
    for name in MISMATCH_FIELDS:
        sign = 1.0 if rng.random() < 0.5 else -1.0
        factors[name] = float(1.0 + sign * rng.uniform(low, high))
    changes = {name: getattr(plant, name) * f for name, f in factors.items()}
    return dataclasses.replace(plant, **changes), factors


def controller_dynamics(model: ControllerModel, seed: int = 0, nn_path: Path | None = None) -> tuple[Any, dict]:
    """The dynamics MPPI plans with and a description of it for summary.json."""
    from costmap_data.control.dynamics import AutoRallyNNDynamics, BicycleDynamics

    if model is ControllerModel.bicycle_nominal:
        return BicycleDynamics(VehicleParams()), {"model": model.value}
    if model is ControllerModel.bicycle_mismatch:
        params, factors = mismatched_params(seed)
        return BicycleDynamics(params), {"model": model.value, "seed": seed, "factors": factors}
    path = Path(nn_path) if nn_path is not None else SHIPPED_NNET
    if not path.is_file():
        raise ControlError("controller network file not found", path=path,
                           hint="fit one with `costmap-data fit-dynamics SYNTH_OUT --out model.npz` and pass "
                                "--dynamics-model, or use --controller-model bicycle-mismatch")
    return AutoRallyNNDynamics.from_npz(path), {"model": model.value, "file": str(path)}
