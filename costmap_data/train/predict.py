"""Cost maps from a trained run: the library calls evaluation and driving use, and the ``predict`` stage.

``load_model(run_dir)`` rebuilds the network of ``RUN/checkpoints/best.pt`` (or ``last.pt``) and returns it with
the normalisation it was trained with; ``predict_images(model, norm, images)`` maps uint8 BGR camera images of any
size to ``(N, 128, 160)`` float32 costs clipped to [0, 1] (1 = no track, "white"). Images whose size differs from
the network input are resized with ``INTER_AREA`` (the training loader decodes exact 2x/4x/8x JPEG reductions in
the DCT domain instead; both are area averages).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from costmap_data.errors import InputError, TrainError
from costmap_data.imaging import decode_image
from costmap_data.label.manifest import MANIFEST, Normalization, read_manifest
from costmap_data.train.checkpoint import BEST, CHECKPOINTS, LAST, load_checkpoint
from costmap_data.train.models import CostmapNet, NetConfig, build_model

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def load_model(run_dir: Path | str, device: str | torch.device = "cpu", which: str = "best"
               ) -> tuple[CostmapNet, Normalization]:
    """(model in eval mode on ``device``, its Normalization) from ``RUN/checkpoints/<which>.pt``.

    ``which`` is ``best`` (falls back to ``last`` when a run never validated) or ``last``, or a path to a
    ``.pt`` file. Raises :class:`TrainError` naming the file when it is missing or unreadable.
    """
    run_dir = Path(run_dir)
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise TrainError(f"device {device!r} requested but CUDA is not available", hint="use --device cpu")
    if which.endswith(".pt"):
        path = Path(which)
    else:
        if which not in ("best", "last"):
            raise TrainError(f"unknown checkpoint {which!r}", hint="use best, last or a path to a .pt file")
        path = run_dir / CHECKPOINTS / (BEST if which == "best" else LAST)
        if which == "best" and not path.is_file():
            path = run_dir / CHECKPOINTS / LAST
    if not run_dir.is_dir() and not which.endswith(".pt"):
        raise TrainError("run folder not found", path=run_dir, hint="pass the --out folder of costmap-data train")
    ckpt = load_checkpoint(path, map_location="cpu")
    model = build_model(NetConfig.model_validate(ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    model.eval().to(device)
    return model, Normalization.from_dict(ckpt["normalization"], path)


def predict_images(model: CostmapNet, norm: Normalization, images_bgr: Sequence[np.ndarray] | np.ndarray, *,
                   batch_size: int = 16, clip: bool = True) -> np.ndarray:
    """Cost maps ``(N, 128, 160)`` float32 for uint8 BGR images ``(H, W, 3)`` (a list, or an ``(N, H, W, 3)`` array).

    With ``clip`` the linear network output is clipped to [0, 1], the range of the targets.
    """
    import cv2

    w, h = model.cfg.input_size
    device = next(model.parameters()).device
    out: list[np.ndarray] = []
    n = len(images_bgr)
    for a in range(0, n, batch_size):
        chunk = []
        for img in images_bgr[a : a + batch_size]:
            img = np.asarray(img)
            if img.ndim != 3 or img.shape[2] != 3:
                raise InputError(f"expected a BGR image (H, W, 3), got shape {img.shape}")
            if img.shape[:2] != (h, w):
                img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            chunk.append(img)
        x = torch.from_numpy(norm.apply(np.stack(chunk))).to(device)
        with torch.no_grad():
            y = model(x)[:, 0]
        if clip:
            y = y.clamp(0.0, 1.0)
        out.append(y.float().cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, *model.cfg.output_size[::-1]), np.float32)


@dataclass
class PredictResult:
    """Outcome of :func:`predict`: how many cost maps were written where."""

    out_dir: Path
    count: int
    names: list[str] = field(default_factory=list)


def _items(source: Path, size: tuple[int, int]) -> Iterator[tuple[str, np.ndarray]]:
    """(output name, uint8 BGR image at ``size``) for every image of ``source``."""
    if source.is_file() and source.suffix.lower() in IMAGE_SUFFIXES:
        yield source.stem, _read_image(source, size)
    elif source.is_file() and source.suffix.lower() == ".h5":
        yield from _shard_items(source, source.stem, size)
    elif source.is_dir() and (source / MANIFEST).is_file():
        manifest = read_manifest(source)
        for run, entry in manifest.runs.items():
            for shard in entry.get("shards", []):
                yield from _shard_items(source / shard, f"{run}/{Path(shard).stem}", size)
    elif source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise InputError("folder has no .jpg/.jpeg/.png images and no manifest.json", path=source,
                             hint="pass images, a shard (.h5) or a labelled DATA folder")
        for p in files:
            yield p.stem, _read_image(p, size)
    else:
        raise InputError("not an image, a shard (.h5), an image folder or a DATA folder", path=source,
                         hint="check the path")


def _read_image(path: Path, size: tuple[int, int]) -> np.ndarray:
    try:
        return decode_image(path.read_bytes(), size)
    except ValueError as err:
        raise InputError(f"cannot decode image: {err}", path=path) from err


def _shard_items(path: Path, prefix: str, size: tuple[int, int]) -> Iterator[tuple[str, np.ndarray]]:
    from costmap_data.shards.reader import open_shard

    with open_shard(path) as shard:
        if "image" not in shard:
            raise InputError(f"shard ({shard.schema}) has no 'image' dataset", path=path,
                             hint="pass a labelled or raw-frames shard")
        index = shard.read("frame_index") if "frame_index" in shard else np.arange(shard.frames)
        for row in range(shard.frames):
            try:
                img = decode_image(shard.read("image", row), size)
            except ValueError as err:
                raise InputError(f"frame {row}: cannot decode image: {err}", path=path) from err
            yield f"{prefix}_{int(index[row]):06d}", img


def predict(run_dir: Path, source: Path, out_dir: Path, *, device: str = "cpu", which: str = "best",
            batch_size: int = 16, progress: Callable[[int], None] | None = None) -> PredictResult:
    """Write ``<name>.png`` (cost x 255, grey; white = no track) and ``<name>.npy`` ((128, 160) float32 in [0, 1])
    under ``out_dir`` for every image of ``source``: an image file, an image folder, a shard or a DATA folder
    (every run of its manifest, in ``out_dir/<run>/``). ``progress`` receives the running count.
    """
    import cv2

    from costmap_data.io import atomic_path

    model, norm = load_model(run_dir, device, which)
    if not source.exists():
        raise InputError("input not found", path=source, hint="pass images, a shard (.h5) or a DATA folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    names: list[str] = []
    pending: list[tuple[str, np.ndarray]] = []

    def flush() -> None:
        costs = predict_images(model, norm, [img for _, img in pending], batch_size=batch_size)
        for (name, _img), cost in zip(pending, costs, strict=True):
            target = out_dir / name
            target.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(target.parent / f"{target.name}.npy") as tmp:
                with open(tmp, "wb") as fh:
                    np.save(fh, cost.astype(np.float32))
            ok, png = cv2.imencode(".png", np.round(cost * 255).astype(np.uint8))
            if not ok:
                raise InputError("PNG encoding failed", path=target)
            with atomic_path(target.parent / f"{target.name}.png") as tmp:
                tmp.write_bytes(png.tobytes())
            names.append(name)
        pending.clear()
        if progress is not None:
            progress(len(names))

    for item in _items(source, model.cfg.input_size):
        pending.append(item)
        if len(pending) == batch_size:
            flush()
    if pending:
        flush()
    return PredictResult(out_dir, len(names), names)
