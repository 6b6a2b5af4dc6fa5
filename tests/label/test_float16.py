"""The labeller's float16 conversion equals numpy's ``astype(np.float16)`` bit for bit."""

from __future__ import annotations

import warnings

import numpy as np

from costmap_data.label.chunks import to_float16


def test_to_float16_equals_numpy_on_every_float32_class() -> None:
    rng = np.random.default_rng(0)
    bits = rng.integers(0, 2**32, 1 << 18, dtype=np.uint64).astype(np.uint32)
    values = bits.view(np.float32)
    special = np.array([0.0, -0.0, 1.0, 1 - 1e-3, 65504, 65519.99, 65520, 1e9, -1e9, np.inf, -np.inf,
                        6e-8, 2.98e-8, 1e-45, -3e-5], np.float32)
    values = np.concatenate([np.where(np.isnan(values), 0.5, values), special, rng.random(4096, np.float32)])
    values = values[: len(values) // 64 * 64].reshape(-1, 8, 8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy warns on overflow to inf
        want = values.astype(np.float16)
    got = to_float16(values)
    assert got.dtype == np.float16 and got.shape == values.shape
    assert np.array_equal(got.view(np.uint16), want.view(np.uint16))


def test_to_float16_with_nan_goes_through_numpy() -> None:
    values = np.linspace(0, 1, 2 * 16 * 20, dtype=np.float32).reshape(2, 16, 20)
    values[1, 3, 4] = np.nan
    got = to_float16(values)
    assert np.array_equal(got.view(np.uint16), values.astype(np.float16).view(np.uint16))
    assert to_float16(np.zeros((0, 4, 5), np.float32)).shape == (0, 4, 5)
