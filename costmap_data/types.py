"""The package's numpy array type aliases (annotations only: the shapes are in each function's docstring)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
I64 = NDArray[np.int64]
U8 = NDArray[np.uint8]
Bool = NDArray[np.bool_]

__all__ = ["F64", "F32", "I64", "U8", "Bool"]
