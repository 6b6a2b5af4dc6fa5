"""Errors of the bag commands beyond :class:`~costmap_data.errors.BagError` (see also reader/detect)."""

from __future__ import annotations

from costmap_data.errors import StageFailed


class BagsFailed(StageFailed):
    """Some logs failed (each was reported on its own line); the others were read/written."""

    def __init__(self, stage: str, failed: dict[str, str], *, total: int) -> None:
        super().__init__(stage, failed)
        self.total = total
        names = ", ".join(sorted(failed))
        self.message = (
            f"{stage}: {len(failed)} of {total} log(s) failed ({names}; reasons above), "
            f"the other {total - len(failed)} were done"
        )
        self.args = (self.message,)
