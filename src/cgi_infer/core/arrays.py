"""The array type aliases every module uses: batched ``(n, ...)`` numpy arrays."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: float64 arrays (positions m, times s, wrenches N / N m, ...).
FloatArray = NDArray[np.float64]
#: int64 arrays (time stamps in ns, indices).
IntArray = NDArray[np.int64]
#: boolean masks.
BoolArray = NDArray[np.bool_]
