"""pytest fixtures of the bags tests; the log-building helpers are in bagfixtures.py (import them from there:
a bare `from conftest import ...` would pick up whichever conftest module pytest loaded first)."""

from pathlib import Path
from typing import Any

import pytest

from tests.bags.bagfixtures import Synth, make_log


@pytest.fixture
def synth_log(tmp_path: Path):
    """Factory: ``synth_log(fmt, name=..., **kw)`` -> :class:`Synth` under ``tmp_path/bags``."""

    def make(fmt: str, name: str = "run1", **kw: Any) -> Synth:
        return make_log(tmp_path / "bags", fmt, name, **kw)

    return make
