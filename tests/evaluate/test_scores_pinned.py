"""scores.json of the tiny fixture's trained runs is pinned: a refactor of evaluate must leave it bit-identical.

The digest is sha256 of the file's bytes with the two path fields (``run_dir``, ``data_dir``, which name this
session's temporary folders) set to ``""``. A deliberate change of the scores (a new metric, a new breakdown)
updates ``PINNED`` in the same commit and says why.
"""

import hashlib
import json
import os
from pathlib import Path

import pytest

from costmap_data.evaluate.evaluate import EvaluateConfig, evaluate

PIN_DIR = os.environ.get("COSTMAP_PIN_DIR", "")
PINNED = {
    "topdown": "178a33214419fee1d158259599190d3525ce05d008df460cdf31f49cbd4acd34",
    "imageplane": "2eee8b15fce78f833ca7ba336fc234fa9209c3d1f9aeedb2ea86b1a0e842a8be",
}


def scores_digest(path: Path) -> str:
    """sha256 of ``scores.json`` re-serialised exactly as the stage writes it, paths blanked."""
    scores = json.loads(path.read_text(encoding="utf-8"))
    scores["run_dir"] = scores["data_dir"] = ""
    text = json.dumps(scores, indent=2, sort_keys=True, default=str) + "\n"
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@pytest.mark.parametrize("target", ["topdown", "imageplane"])
def test_scores_json_is_pinned(tiny_labelled: Path, tiny_runs: dict[str, Path], tmp_path: Path,
                               one_torch_thread: None, target: str) -> None:
    result = evaluate(tiny_runs[target], tiny_labelled, EvaluateConfig(device="cpu"), out_dir=tmp_path / "eval")
    digest = scores_digest(result.out_dir / "scores.json")
    if PIN_DIR:  # PIN_DIR=... keeps a copy of the run, data and scores to compare two versions of the code by hand
        import shutil

        shutil.copytree(result.out_dir, Path(PIN_DIR) / f"eval-{target}", dirs_exist_ok=True)
        shutil.copytree(tiny_runs[target], Path(PIN_DIR) / f"run-{target}", dirs_exist_ok=True)
        shutil.copytree(tiny_labelled, Path(PIN_DIR) / "DATA", dirs_exist_ok=True)
    assert digest == PINNED[target]
