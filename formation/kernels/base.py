"""What the kernels share: the switch (numba imports or not), the decorator, the guard that
runs before any kernel's first call, and the conversion of their inputs."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar, cast

import numpy as np

from formation import kernel_cache

try:
    import numba

    AVAILABLE = True
except ImportError:  # the numpy reference runs instead
    AVAILABLE = False

F = TypeVar("F", bound=Callable)
_DISPATCHERS: list = []  # every kernel's numba dispatcher, in the order defined
_fresh = False


def jit(fn: F) -> F:
    """numba.njit when numba imports (the function as it is otherwise: never called then,
    control_step refuses compiled=True), compiled when first called, never when defined.
    Its on-disk cache (numba's cache=True) is enabled by :func:`fresh`, not here: numba
    creates the cache directory when caching is enabled. A kernel may call those of other
    modules of this package: fresh drops the caches when any of them changes."""
    if not AVAILABLE:
        return fn
    dispatcher = numba.njit(fn)
    if hasattr(dispatcher, "enable_caching"):  # NUMBA_DISABLE_JIT=1: njit gives fn back, run as Python
        _DISPATCHERS.append(dispatcher)
    return cast(F, dispatcher)


def dispatchers() -> list:
    """The numba dispatchers of every kernel defined so far (empty without numba); each one's
    ``signatures`` lists what it has been compiled (or loaded) for."""
    return list(_DISPATCHERS)


def fresh() -> None:
    """Before any kernel's first call (formation.kernels.step.tick_plan, which every compiled
    path starts from, calls it), once a process: drop the kernels' on-disk cache if their
    sources changed (formation.kernel_cache), then enable it for every kernel (numba's
    cache=True: what is compiled is written, what was is loaded). Without numba nothing."""
    global _fresh
    if not AVAILABLE or _fresh:
        return
    kernel_cache.drop_stale()
    for dispatcher in _DISPATCHERS:
        dispatcher.enable_caching()
    _fresh = True


def f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def i64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)
