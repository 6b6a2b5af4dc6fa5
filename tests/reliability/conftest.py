"""Session fixtures of the fault-injection suite: the tiny undamaged logs, built once."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.reliability.damage import make_logs


@pytest.fixture(scope="session")
def tiny_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``{"ros1", "ros2", "mcap"}`` -> one undamaged tiny log of that format."""
    return make_logs(tmp_path_factory.mktemp("logs"))
