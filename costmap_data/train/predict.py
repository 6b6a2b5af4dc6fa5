"""The ``predict`` stage: cost maps of a trained run for images, an image folder, a shard or a DATA folder.

Loading the run and predicting is :class:`costmap_data.inference.Predictor`'s; this module finds the images and
writes ``<name>.png`` / ``<name>.npy``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from costmap_data.errors import InputError
from costmap_data.imaging import decode_image
from costmap_data.label.manifest import MANIFEST, read_manifest

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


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
    from costmap_data.label.dataset import LabeledShard
    from costmap_data.shards.layout import LABELED
    from costmap_data.shards.reader import open_shard

    with open_shard(path) as shard:
        labelled = LabeledShard(shard) if shard.schema == LABELED else None
        if labelled is None and "image" not in shard:
            raise InputError(f"shard ({shard.schema}) has no 'image' dataset", path=path,
                             hint="pass a labelled or raw-frames shard")
        index = shard.read("frame_index") if "frame_index" in shard else np.arange(shard.frames)
        try:
            for row in range(shard.frames):  # a labelled shard's images may live in the run's raw shards
                data = labelled.image_bytes(row) if labelled is not None else shard.read("image", row)
                try:
                    img = decode_image(data, size)
                except ValueError as err:
                    raise InputError(f"frame {row}: cannot decode image: {err}", path=path) from err
                yield f"{prefix}_{int(index[row]):06d}", img
        finally:
            if labelled is not None:
                labelled.close()


def predict(run_dir: Path, source: Path, out_dir: Path, *, device: str = "cpu", which: str = "best",
            batch_size: int = 16, progress: Callable[[int], None] | None = None) -> PredictResult:
    """Write ``<name>.png`` (cost x 255, grey; white = no track) and ``<name>.npy`` ((128, 160) float32 in [0, 1])
    under ``out_dir`` for every image of ``source``: an image file, an image folder, a shard or a DATA folder
    (every run of its manifest, in ``out_dir/<run>/``). ``progress`` receives the running count.
    """
    import cv2

    from costmap_data.inference import Predictor
    from costmap_data.io import atomic_path

    predictor = Predictor.load(run_dir, device, which)
    if not source.exists():
        raise InputError("input not found", path=source, hint="pass images, a shard (.h5) or a DATA folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    names: list[str] = []
    pending: list[tuple[str, np.ndarray]] = []

    def flush() -> None:
        costs = predictor.predict([img for _, img in pending], batch_size=batch_size)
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

    for item in _items(source, predictor.input_size):
        pending.append(item)
        if len(pending) == batch_size:
            flush()
    if pending:
        flush()
    return PredictResult(out_dir, len(names), names)
