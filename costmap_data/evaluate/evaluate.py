"""``costmap-data evaluate``: score a trained run on the labelled data as the paper does, and explain it.

Writes ``RUN/eval/`` (or ``--out``): ``scores.json`` (overall paper score, per run, by speed, by curvature, by
distance ahead; for image-plane runs also the score after projecting the prediction into the top-down frame and
the fraction of the top-down track it covers), figures (best/median/worst grids, reprojection comparison,
ablation sensitivity maps) and ``report.md`` / ``report.html``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field

from costmap_data.config import StageConfig
from costmap_data.errors import EvaluateError
from costmap_data.shards.verify import verify_shards

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from costmap_data.evaluate.metrics_pass import EvidencePass
    from costmap_data.evaluate.scoring import Scores
    from costmap_data.geometry.reproject import Reprojector
    from costmap_data.inference import Predictor
    from costmap_data.label.dataset import FrameRef

Progress = Callable[[int, int], None]


class EvaluateConfig(StageConfig):
    """Settings of one evaluation."""

    split: str = Field("test", description="manifest split to score: test (val chose the checkpoint), val or train")
    ablation: bool = Field(False, description="run the occlusion ablation study")
    boxes: list[int] = Field([6, 10, 20], description="ablation box sizes, pixels of the network input")
    ablation_frames: int = Field(3, ge=1, description="frames (evenly spaced in score rank) to ablate")
    batch_size: int = Field(16, ge=1, description="frames per forward pass")
    device: str = Field("auto", description="auto, cpu or cuda")
    max_frames: int | None = Field(None, ge=1, description="score at most this many frames (evenly spaced)")
    evidence: bool = Field(True, description="baselines fitted on train, ceiling, skill, false track, intervals")
    bootstrap_block: int = Field(100, ge=1, description="interval bootstrap: block of consecutive scored frames")
    bootstrap_reps: int = Field(1000, ge=10, description="interval bootstrap: resamples (seeded by bootstrap_seed)")
    bootstrap_seed: int = Field(0, description="seed of the interval bootstrap")
    crash_threshold: float | None = Field(None, gt=0, description="false track: cost below it is drivable (None: "
                                          "the closed loop's MPPIConfig.crash_threshold)")


@dataclass
class EvaluateResult:
    """Paths of what was written and the headline numbers."""

    out_dir: Path
    scores: dict[str, Any]
    """The body of ``scores.json``."""
    figures: list[Path] = field(default_factory=list)
    skipped: bool = False
    """True when the same checkpoint, data and config were already evaluated into ``out_dir`` (a no-op)."""
    result: Scores | None = None
    """The typed scores of this pass (None when skipped)."""


def split_refs(data_dir: Path, split: str, max_frames: int | None = None) -> list[FrameRef]:
    """The frames of ``split`` to score: all of them, or ``max_frames`` evenly spaced."""
    from costmap_data.label.dataset import split_frames
    from costmap_data.label.manifest import read_manifest

    manifest = read_manifest(data_dir)
    if not manifest.splits.get(split):
        raise EvaluateError(f"the manifest has no {split!r} runs", path=data_dir / "manifest.json",
                            hint="label more than one run, or pass --split train")
    refs = split_frames(manifest, split)
    if max_frames is not None and len(refs) > max_frames:
        pick = np.unique(np.linspace(0, len(refs) - 1, max_frames).astype(int))
        refs = [refs[k] for k in pick]
    return refs


def load_predictor(run_dir: Path, device: str) -> Predictor:
    """The run's network; :class:`EvaluateError` when ``run_dir`` is not a training run."""
    from costmap_data.inference import Predictor

    if not (Path(run_dir) / "config.json").is_file():
        raise EvaluateError("no config.json: not a training run", path=run_dir,
                            hint="pass the --out folder of `costmap-data train`")
    return Predictor.load(run_dir, device)


def scores_document(scores: Scores, predictor: Predictor, config: EvaluateConfig, run_dir: Path,
                    data_dir: Path) -> dict[str, Any]:
    """``scores.json``'s content (without the ablation, added by :func:`ablation_study`)."""
    return {"target": predictor.target, "preset": predictor.preset, "split": config.split, **scores.to_json(),
            "run_dir": str(run_dir), "data_dir": str(data_dir)}


def write_figures(out: Path, predictor: Predictor, scores: Scores, reprojector: Reprojector) -> list[Path]:
    """``frames.png`` (best, median, worst) and ``reprojection.png`` (the median frame)."""
    from costmap_data.evaluate.panels import frame_grid, reprojection_figure

    order = scores.ranked()
    picks = {"worst": order[0], "median": order[len(order) // 2], "best": order[-1]}
    return [frame_grid(out / "frames.png", predictor, picks, reprojector),
            reprojection_figure(out / "reprojection.png", predictor, picks["median"], reprojector)]


def ablation_study(out: Path, predictor: Predictor, scores: Scores, config: EvaluateConfig
                   ) -> tuple[dict[str, Any], list[Path]]:
    """Occlusion sensitivity of ``config.ablation_frames`` frames evenly spaced in score rank.

    Returns ``scores.json``'s ``ablation`` entry (``{"RUN#INDEX": {box: {base_error, max_increase}}}``) and the
    ``ablation_<n>.png`` figures.
    """
    from costmap_data.evaluate.ablation import occlusion_sensitivity
    from costmap_data.evaluate.panels import ablation_figure
    from costmap_data.label.dataset import open_labeled

    order = scores.ranked()
    chosen = [order[int(k)] for k in np.linspace(0, len(order) - 1, config.ablation_frames)]
    entry: dict[str, Any] = {}
    figures: list[Path] = []
    for n, ref in enumerate(chosen):
        with open_labeled(ref.path) as shard:
            img = shard.encoded_image(ref.index)
            truth = shard.targets(predictor.target, [ref.index])[0]
            mask = shard.score_masks(predictor.target, [ref.index])[0]
        x = predictor.normalise_encoded([img])[0]
        sens = []
        for b in config.boxes:  # tens of seconds each on a CPU: say where it is
            log.info("evaluate: ablation frame %d/%d (%s #%d), box %d px", n + 1, len(chosen), ref.run, ref.index, b)
            sens.append(occlusion_sensitivity(predictor.forward_normalised, x, truth, mask, b))
        figures.append(ablation_figure(out / f"ablation_{n}.png", predictor, img, sens))
        entry[f"{ref.run}#{ref.index}"] = {
            str(s.box): {"base_error": s.base_error, "max_increase": float(s.error_increase.max())} for s in sens}
    return entry, figures


def evidence_pass(predictor: Predictor, data_dir: Path, out: Path, config: EvaluateConfig) -> EvidencePass:
    """Baselines fitted on the train split (cached in ``out``) and the per-frame evidence accumulator."""
    from costmap_data.evaluate.metrics import default_crash_threshold
    from costmap_data.evaluate.metrics_pass import EvidencePass, fit_baselines

    threshold = config.crash_threshold if config.crash_threshold is not None else default_crash_threshold()
    native = tuple(int(v) for v in predictor.model.cfg.native_size)
    return EvidencePass(predictor.target, fit_baselines(data_dir, out), (native[0], native[1]), threshold,
                        config.bootstrap_block, config.bootstrap_reps, config.bootstrap_seed)


def evaluate(run_dir: Path, data_dir: Path, config: EvaluateConfig, out_dir: Path | None = None,
             progress: Progress | None = None) -> EvaluateResult:
    """Score the run in ``run_dir`` on ``data_dir``'s split; see the module docstring. A second evaluation into
    the same folder while this one runs is refused (:func:`costmap_data.stage.output_lock`)."""
    from costmap_data.stage import output_lock

    with output_lock(Path(out_dir) if out_dir is not None else Path(run_dir) / "eval", "evaluate"):
        return _evaluate(run_dir, data_dir, config, out_dir, progress)


def _evaluate(run_dir: Path, data_dir: Path, config: EvaluateConfig, out_dir: Path | None,
              progress: Progress | None) -> EvaluateResult:
    """:func:`evaluate` under its lock."""
    from costmap_data.evaluate.report import write_report
    from costmap_data.evaluate.scoring import score_frames
    from costmap_data.io import atomic_write_json
    from costmap_data.stage import StageRun

    predictor = load_predictor(run_dir, config.device)
    refs = split_refs(Path(data_dir), config.split, config.max_frames)
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "eval"
    out.mkdir(parents=True, exist_ok=True)
    checkpoints = sorted((Path(run_dir) / "checkpoints").glob("*.pt"))
    shards = sorted({ref.path for ref in refs})
    record = StageRun(out, "evaluate", config, [*checkpoints, Path(data_dir) / "manifest.json", *shards])
    if record.up_to_date and (out / "scores.json").is_file():
        return EvaluateResult(out, load_scores(out / "scores.json"), sorted(out.glob("*.png")), skipped=True)
    log.info("evaluate: checking %d shard(s)", len(shards))
    verify_shards(shards, EvaluateError)  # once per run: a corrupt shard stops it, named
    record.begin()

    if config.evidence:
        log.info("evaluate: baselines from the train split (cached in %s)", out / "baselines.npz")
    evidence = evidence_pass(predictor, Path(data_dir), out, config) if config.evidence else None
    scores, reprojector = score_frames(predictor, refs, config.batch_size, progress, evidence)
    if not scores.frames or scores.overall.count == 0 or reprojector is None:
        raise EvaluateError(f"no track pixels in the {config.split!r} split to score", path=data_dir)
    document = scores_document(scores, predictor, config, run_dir, data_dir)
    if evidence is not None:
        from costmap_data.evaluate.metrics_pass import checkpoint_provenance

        document["evidence"] = {"checkpoint": checkpoint_provenance(Path(run_dir), config.split),
                                **evidence.to_json()}
    log.info("evaluate: figures")
    figures = write_figures(out, predictor, scores, reprojector)
    if config.ablation:
        document["ablation"], more = ablation_study(out, predictor, scores, config)
        figures += more
    atomic_write_json(out / "scores.json", document)
    config.save(out / "eval_config.json")
    write_report(out, document, figures)
    record.complete({"score": document["score"], "frames": document["frames"]})
    return EvaluateResult(out_dir=out, scores=document, figures=figures, result=scores)


def load_scores(run_dir: Path) -> dict[str, Any]:
    """Read ``RUN/eval/scores.json`` (or a scores.json path) with a clear error when absent."""
    path = Path(run_dir)
    path = path if path.suffix == ".json" else path / "eval" / "scores.json"
    if not path.is_file():
        raise EvaluateError("no scores.json", path=path, hint="run `costmap-data evaluate RUN --data DATA` first")
    return json.loads(path.read_text(encoding="utf-8"))
