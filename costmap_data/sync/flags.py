"""Per-frame quality: why a synced frame is not usable (reason codes stored in ``poses.h5``).

Every frame is kept; ``usable`` is False and ``reason`` names the first problem found, in this priority:

1. ``time_jump`` — the camera clock stepped: the frame's header − log time differs from the run's typical value
   by more than ``time_jump_ms`` (the log/receive clock does not jump, so the step is visible there), or the
   pose track itself is ambiguous at that stamp (its stamp cannot be trusted, so this comes first);
2. ``outside_pose_range`` — the (corrected) stamp lies before the first or after the last pose sample;
3. ``gap_too_long`` — the pose samples bracketing the stamp are more than ``max_gap_ms`` apart;
4. ``no_fix`` — the GPS message nearest in time reports no fix (``status < 0``);
5. ``gps_dropout`` — the valid GPS fixes bracketing the stamp are more than ``gps_max_gap_ms`` apart (or there
   is none on one side): the map alignment / filter is not supported by GPS there;
6. ``invalid_pose`` — the interpolated pose is not finite (non-finite samples in the source).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from costmap_data.types import F64, I64
from costmap_data.types import Bool as B

REASONS: dict[int, str] = {
    0: "ok",
    1: "gap_too_long",
    2: "gps_dropout",
    3: "outside_pose_range",
    4: "time_jump",
    5: "no_fix",
    6: "invalid_pose",
}
"""Reason code -> name, as written to the ``reason`` dataset's ``reason_codes`` attribute."""
CODE = {name: code for code, name in REASONS.items()}

NO_GPS_STATUS = -1
"""``gps_status`` of a frame when the run has no GPS at all (ROS ``STATUS_NO_FIX``)."""


def camera_time_jumps(header_ns: I64, log_ns: I64, threshold_ns: int, window: int = 25) -> B:
    """Frames whose ``header − log`` time sits more than ``threshold_ns`` away from the run's median.

    The receive (log) clock is monotonic and steady while a camera clock may step; the run's median picks the
    majority's clock, so after a step the frames on the minority side are flagged. ``header − log`` is first
    passed through a running median of ``window`` frames, so a burst of late-logged frames (a recorder stall,
    shorter than half the window) is not mistaken for a clock step, while a step that lasts is.
    """
    d = np.asarray(header_ns, dtype=np.int64) - np.asarray(log_ns, dtype=np.int64)
    if len(d) == 0:
        return np.zeros(0, dtype=bool)
    ref = np.median(d)
    size = max(1, min(window, len(d)) | 1)  # odd
    smooth = running_median(d.astype(np.float64), size)
    return np.abs(smooth - ref) > threshold_ns


def running_median(x: F64, size: int, block: int = 1 << 16) -> F64:
    """Median of each odd ``size`` window centred on every sample, the ends padded with the end values: exactly
    ``scipy.ndimage.median_filter(x, size, mode="nearest")`` of a 1-D array (the middle value of each window),
    without importing scipy.ndimage (~0.2-0.4 CPU-s per sync process); ``block`` windows at a time."""
    from numpy.lib.stride_tricks import sliding_window_view

    half = size // 2
    padded = np.pad(np.asarray(x, dtype=np.float64), half, mode="edge")
    windows = sliding_window_view(padded, size)
    out = np.empty(len(x))
    for a in range(0, len(x), block):
        out[a:a + block] = np.partition(windows[a:a + block], half, axis=1)[:, half]
    return out


def bracket_gap(sample_ns: I64, query_ns: I64) -> I64:
    """Gap (ns) between the samples bracketing each query; ``int64 max`` when a side has none."""
    s = np.asarray(sample_ns, dtype=np.int64)
    q = np.asarray(query_ns, dtype=np.int64)
    big = np.iinfo(np.int64).max
    if len(s) == 0:
        return np.full(len(q), big, dtype=np.int64)
    right = np.searchsorted(s, q, side="left")
    left = np.searchsorted(s, q, side="right") - 1
    has = (left >= 0) & (right < len(s))
    gap = np.full(len(q), big, dtype=np.int64)
    gap[has] = s[np.minimum(right[has], len(s) - 1)] - s[np.maximum(left[has], 0)]
    return gap


def nearest_status(gps_ns: I64, status: NDArray[np.int8], query_ns: I64) -> NDArray[np.int8]:
    """Fix status of the GPS message nearest in time to each query (``NO_GPS_STATUS`` without GPS)."""
    g = np.asarray(gps_ns, dtype=np.int64)
    q = np.asarray(query_ns, dtype=np.int64)
    if len(g) == 0:
        return np.full(len(q), NO_GPS_STATUS, dtype=np.int8)
    i = np.clip(np.searchsorted(g, q), 1, max(len(g) - 1, 1))
    if len(g) == 1:
        return np.full(len(q), status[0], dtype=np.int8)
    nearer_left = (q - g[i - 1]) <= (g[i] - q)
    return np.asarray(status, dtype=np.int8)[np.where(nearer_left, i - 1, i)]


def reasons(
    *,
    inside: B,
    jump: B,
    gap_ns: I64,
    max_gap_ns: int,
    gps_status: NDArray[np.int8],
    gps_gap_ns: I64,
    gps_max_gap_ns: int,
    finite: B | None = None,
) -> NDArray[np.uint8]:
    """Reason code (N,) u1 per frame, first problem wins (see the module docstring)."""
    n = len(inside)
    out = np.zeros(n, dtype=np.uint8)
    checks = [
        (jump, "time_jump"),
        (~inside, "outside_pose_range"),
        (gap_ns > max_gap_ns, "gap_too_long"),
        (gps_status < 0, "no_fix"),
        (gps_gap_ns > gps_max_gap_ns, "gps_dropout"),
        (np.zeros(n, bool) if finite is None else ~np.asarray(finite, bool), "invalid_pose"),
    ]
    for mask, name in checks:
        out[(out == 0) & mask] = CODE[name]
    return out


def histogram(reason: NDArray[np.uint8]) -> dict[str, int]:
    """Counts of every reason name (zeros included) for the report."""
    counts = np.bincount(np.asarray(reason, dtype=np.int64), minlength=len(REASONS))
    return {REASONS[c]: int(counts[c]) for c in sorted(REASONS)}
