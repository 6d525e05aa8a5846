"""What the kernels share: the switch (numba imports or not), the decorator and the
conversion of their inputs."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar, cast

import numpy as np

try:
    import numba

    AVAILABLE = True
except ImportError:  # the numpy reference runs instead
    AVAILABLE = False

F = TypeVar("F", bound=Callable)


def jit(fn: F) -> F:
    """numba.njit(cache=True) when numba imports (the function as it is otherwise: never
    called then, control_step refuses compiled=True). A kernel may call those of other
    modules of this package: formation.kernels drops the caches when any of them changes."""
    return cast(F, numba.njit(cache=True)(fn)) if AVAILABLE else fn


def f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def i64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)
