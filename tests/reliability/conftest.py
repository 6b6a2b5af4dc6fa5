"""Session fixtures of the fault-injection suite: the tiny undamaged logs and their clean extraction, built once."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.reliability.damage import Clean, extract_clean, make_logs


@pytest.fixture(scope="session")
def tiny_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``{"ros1", "ros2", "mcap"}`` -> one undamaged tiny log of that format."""
    return make_logs(tmp_path_factory.mktemp("logs"))


@pytest.fixture(scope="session")
def clean(tiny_logs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Clean]:
    """format -> what extracting the undamaged log gives (frame digests, extracted counts per topic)."""
    return extract_clean(tiny_logs, tmp_path_factory.mktemp("clean"))
