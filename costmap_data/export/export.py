"""``export_run``: the network of a run, with its normalisation, as an ONNX or TorchScript file."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from costmap_data.errors import ConfigError, TrainError

log = logging.getLogger(__name__)

FORMATS = ("onnx", "torchscript")
INPUT_NAME = "image"
OUTPUT_NAME = "cost"
OPSET = 18


class ExportError(TrainError):
    """The network could not be exported (a missing optional dependency, an exporter failure); exit code 6."""


@dataclass
class ExportResult:
    """What was written."""

    path: Path
    format: str
    input_shape: tuple[str, int, int, int]
    """``("N", H, W, 3)``."""
    output_shape: tuple[str, int, int]
    """``("N", out_h, out_w)``."""
    target: str
    max_abs_diff: float
    """Largest |exported - Predictor.predict| over the check frames (run by the exporter's own runtime)."""
    sidecar: Path
    """``FILE.json``: shapes, names, normalisation and the run it came from."""


def deployable_module(predictor: Any) -> Any:
    """A ``torch.nn.Module``: uint8 BGR (N, H, W, 3) -> float32 (N, out_h, out_w) in [0, 1], on the CPU."""
    import torch

    class Deployable(torch.nn.Module):
        mean: torch.Tensor
        inv_std: torch.Tensor

        def __init__(self, net: torch.nn.Module, mean: tuple[float, ...], std: tuple[float, ...]) -> None:
            super().__init__()
            self.net = net
            self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1))
            self.register_buffer("inv_std", 1.0 / torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1))

        def forward(self, image: torch.Tensor) -> torch.Tensor:
            x = image.permute(0, 3, 1, 2).to(torch.float32)
            x = (x - self.mean) * self.inv_std
            return self.net(x)[:, 0].clamp(0.0, 1.0)

    norm = predictor.normalization
    net = predictor.model.to("cpu").eval()
    return Deployable(net, norm.mean, norm.std).eval()


def _check_frames(predictor: Any, frames: Any | None) -> Any:
    import numpy as np

    if frames is not None:
        return np.ascontiguousarray(frames, dtype=np.uint8)
    w, h = predictor.input_size
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, size=(2, h, w, 3), dtype=np.uint8)


def _export_onnx(module: Any, example: Any, out: Path) -> None:
    import torch

    try:
        import onnx  # noqa: F401  (the exporter needs both; say so clearly)
        import onnxscript  # noqa: F401
    except ImportError as err:
        raise ExportError(f"ONNX export needs the onnx and onnxscript packages ({err})",
                          hint="pip install 'costmap-data[export]'") from err
    batch = torch.export.Dim("N", min=1, max=4096)
    chatter = io.StringIO()  # the exporter prints its steps on stdout, which belongs to the caller
    torch_log = logging.getLogger("torch.onnx")
    level = torch_log.level
    torch_log.setLevel(logging.ERROR)  # "torchvision is not installed" notes are not the user's concern
    try:
        with contextlib.redirect_stdout(chatter), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(module, (example,), str(out), input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                              dynamic_shapes={"image": {0: batch}}, opset_version=OPSET, dynamo=True,
                              external_data=False)
    except Exception as err:  # noqa: BLE001 - exporter failures of any kind become one clear message
        raise ExportError(f"torch.onnx.export failed: {type(err).__name__}: {err}", path=out) from err
    finally:
        torch_log.setLevel(level)
    log.debug("onnx exporter: %s", chatter.getvalue())


def _run_onnx(path: Path, frames: Any) -> Any:
    try:
        import onnxruntime as ort
    except ImportError as err:
        raise ExportError("checking the ONNX file needs onnxruntime",
                          hint="pip install 'costmap-data[export]'") from err
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run([OUTPUT_NAME], {INPUT_NAME: frames})[0]


def _export_torchscript(module: Any, example: Any, out: Path) -> None:
    import torch

    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchScript is deprecated upstream (libtorch loads it); tracer notes
        traced = torch.jit.trace(module, (example,), check_trace=False)
        traced = torch.jit.freeze(traced.eval())
        torch.jit.save(traced, str(out))


def _run_torchscript(path: Path, frames: Any) -> Any:
    import torch

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        loaded = torch.jit.load(str(path), map_location="cpu")
    with torch.no_grad():
        return loaded(torch.from_numpy(frames)).numpy()


def export_run(run_dir: Path, fmt: str, out: Path, *, which: str = "best", check_frames: Any | None = None
               ) -> ExportResult:
    """Write ``out`` (ONNX or TorchScript) from ``RUN/checkpoints/<which>.pt`` and check it against
    :meth:`Predictor.predict` on ``check_frames`` (uint8 (N, H, W, 3) BGR; two random frames by default)."""
    import numpy as np
    import torch

    from costmap_data.inference import Predictor
    from costmap_data.io import atomic_write_text

    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r} is not one of {', '.join(FORMATS)}")
    predictor = Predictor.load(run_dir, device="cpu", which=which)
    module = deployable_module(predictor)
    frames = _check_frames(predictor, check_frames)
    w, h = predictor.input_size
    if frames.ndim != 4 or frames.shape[1:] != (h, w, 3):
        raise ConfigError(f"check frames must be (N, {h}, {w}, 3) uint8 BGR, got {frames.shape}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    example = torch.from_numpy(np.concatenate([frames[:1], frames[:1]]))  # batch 2: torch.export keeps N dynamic
    if fmt == "onnx":
        _export_onnx(module, example, tmp)
        got = _run_onnx(tmp, frames)
    else:
        _export_torchscript(module, example, tmp)
        got = _run_torchscript(tmp, frames)
    want = predictor.predict(frames)
    if got.shape != want.shape or got.dtype != np.float32:
        tmp.unlink(missing_ok=True)
        raise ExportError(f"exported {fmt} output is {got.dtype} {got.shape}, expected float32 {want.shape}")
    diff = float(np.abs(got - want).max()) if len(want) else 0.0
    if diff > 1e-4:
        tmp.unlink(missing_ok=True)
        raise ExportError(f"exported {fmt} output differs from predict by {diff:.2e} (> 1e-4)", path=out)
    tmp.replace(out)
    ow, oh = predictor.output_size
    result = ExportResult(out, fmt, ("N", h, w, 3), ("N", oh, ow), predictor.target, diff,
                          out.with_name(out.name + ".json"))
    atomic_write_text(result.sidecar, json.dumps({
        "format": fmt, "run": str(Path(run_dir).resolve()), "checkpoint": which, "target": predictor.target,
        "preset": predictor.preset,
        "input": {"name": INPUT_NAME, "dtype": "uint8", "shape": list(result.input_shape), "layout": "NHWC",
                  "channel_order": "bgr"},
        "output": {"name": OUTPUT_NAME, "dtype": "float32", "shape": list(result.output_shape),
                   "range": [0.0, 1.0], "meaning": "cost: 0 = track centre, 1 = no track"},
        "normalization_inside": predictor.normalization.to_dict(),
        "max_abs_diff_vs_predict": diff,
    }, indent=2) + "\n")
    return result
