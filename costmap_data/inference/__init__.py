"""Inference: the one place that turns a trained run into cost maps.

``Predictor.load(run_dir, device="auto", which="best")`` rebuilds the network of a run's checkpoint with the
normalisation it was trained with; ``Predictor.predict(images_bgr)`` maps uint8 BGR images to float32 cost maps
``(N, out_h, out_w)`` clipped to [0, 1] (1 = no track, "white"). ``resolve_device`` is the package's one device
resolver (``auto`` -> ``cuda`` when available, else ``cpu``). Used by ``predict``, ``evaluate`` and ``drive``.
Torch is imported inside the functions, so importing this package is cheap.
"""

from costmap_data.inference.device import resolve_device
from costmap_data.inference.predictor import Predictor

__all__ = ["Predictor", "resolve_device"]
