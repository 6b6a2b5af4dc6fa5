"""Checkpoints from elsewhere: a malicious pickle, random bytes, a cut-off file all give one line naming the file;
no code from the file runs and nothing suggests disabling the safe loader."""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from costmap_data.errors import TrainError
from costmap_data.train.checkpoint import FORMAT, load_checkpoint, save_checkpoint


class _Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (os.system, (f"touch {self.marker}",))


def _cases(tmp: Path, marker: Path) -> dict[str, tuple[bytes, str]]:
    good = tmp / "good.pt"
    save_checkpoint(good, {"model": {"w": torch.zeros(4)}})
    data = good.read_bytes()
    zipped = io.BytesIO()
    torch.save({"format": FORMAT, "model": _Payload(marker)}, zipped)
    other = io.BytesIO()
    torch.save({"state_dict": {"w": torch.zeros(2)}}, other)
    return {
        "bare_pickle": (pickle.dumps(_Payload(marker)), "a bare Python pickle, which is not safe to load"),
        "pickle_in_zip": (zipped.getvalue(), "not safe to load: it holds Python objects"),
        "random_bytes": (np.random.default_rng(0).integers(0, 256, 4096, np.uint8).tobytes(), "not a PyTorch file"),
        "truncated": (data[: len(data) // 2], "checkpoint is corrupt or truncated"),
        "empty": (b"", "an empty file"),
        "other_format": (other.getvalue(), "not a costmap-data checkpoint (format None)"),
    }


@pytest.mark.parametrize("case", ["bare_pickle", "pickle_in_zip", "random_bytes", "truncated", "empty",
                                  "other_format"])
def test_foreign_checkpoint_one_clear_line(tmp_path: Path, case: str) -> None:
    marker = tmp_path / "code-ran"
    data, expect = _cases(tmp_path, marker)[case]
    path = tmp_path / f"{case}.pt"
    path.write_bytes(data)
    with pytest.raises(TrainError) as err:
        load_checkpoint(path)
    text = str(err.value)
    assert expect in text
    assert text.startswith(f"{path}:") and "\n" not in text
    assert "weights_only" not in text and "weights only" not in text.lower()
    assert not marker.exists()  # the payload never ran


def test_own_checkpoint_loads(tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "c.pt", {"model": {"w": torch.ones(3)}})
    assert torch.equal(load_checkpoint(tmp_path / "c.pt")["model"]["w"], torch.ones(3))
