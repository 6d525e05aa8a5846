"""What the kernels share: the switch (numba imports or not), the decorator and the
kernels' dispatchers, their interpreted twins, the guard that runs before any kernel's
first call, numba's own set-up, and the conversion of their inputs.

A kernel's **interpreted twin** (:func:`twin`) is a copy of its plain function (the
dispatcher's ``py_func``: code, defaults and closure kept) whose globals are a copy of its
module's in which every kernel is replaced by its own twin: calling a twin never reaches a
dispatcher, so numba compiles nothing. A module's copy is made the first time one of its
functions is twinned, its kernels twinned then (so the twins of a module call each
other), recursively through the modules they call; classes, NamedTuples, constants and
numpy stay as they are. The copy is a snapshot: a module global rebound later is not seen.
A twin runs what ``NUMBA_DISABLE_JIT=1`` would: the same arithmetic line by line in numpy
scalars, except that ``x ** 2`` is libm's pow in Python and a product compiled (the last
bit differs for about one value in 1,200), so the same results within a few ulp
(tests/test_kernel_twin.py), tens of times slower.

While :func:`interpret` is on, a kernel called from Python that has no compiled code in
this process (none compiled, none loaded from the cache) runs its twin instead of being
compiled, and is recorded with the types of its arguments (:func:`pending`), so that
something else can make it ready (:func:`ready`) without running it; once ready it runs
compiled. A first live run flies so while another process compiles the kernels
(companion.compile_law).
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np

from formation import kernel_cache

try:
    import numba
    from numba.core.registry import CPUDispatcher

    # NUMBA_DISABLE_JIT=1: numba's decorators give plain functions, nothing to compile
    AVAILABLE = not numba.config.DISABLE_JIT  # type: ignore[attr-defined]
except ImportError:  # the kernels run as plain Python
    AVAILABLE = False

F = TypeVar("F", bound=Callable)
_DISPATCHERS: list = []  # every kernel's dispatcher, in the order defined
_TWINS: dict[int, types.FunctionType] = {}  # id of a kernel or function -> its twin
_NAMESPACES: dict[int, dict[str, Any]] = {}  # id of a module's globals -> their copy for the twins
_PENDING: dict[int, tuple[Any, tuple]] = {}  # id of a kernel run interpreted -> (kernel, its argument types)
_fresh = False
_interpreting = False
_on_pending: Callable[[], None] | None = None

if AVAILABLE:
    _COMPILED_CALL = CPUDispatcher.__call__

    class Kernel(CPUDispatcher):
        """numba's dispatcher of a kernel, which runs its twin while :func:`interpret` is on
        and it has no compiled code (one Python call more than numba's own: about 0.5 µs)."""

        def __call__(self, *args: Any, **kwargs: Any) -> Any:
            if _interpreting and not self.overloads:
                if id(self) not in _PENDING and not kwargs:
                    _PENDING[id(self)] = (self, tuple(numba.typeof(a) for a in args))
                    if _on_pending is not None:
                        _on_pending()
                return twin(self)(*args, **kwargs)
            return _COMPILED_CALL(self, *args, **kwargs)


def jit(fn: F) -> F:
    """numba's njit (a :class:`Kernel`) when numba imports and its JIT is on (the function
    as it is otherwise: run as plain Python), compiled when first called, never when
    defined. Its on-disk cache (numba's cache=True) is enabled by :func:`fresh`, not here:
    numba creates the cache directory when caching is enabled. A kernel may call those of
    other modules of this package: fresh drops the caches when any of them changes."""
    if not AVAILABLE or numba.config.DISABLE_JIT:  # type: ignore[attr-defined]  # (set from the environment)
        return fn
    kernel = Kernel(py_func=fn, locals={}, targetoptions={"nopython": True, "boundscheck": None})
    _DISPATCHERS.append(kernel)
    return cast(F, kernel)


def dispatchers() -> list:
    """The numba dispatchers of every kernel defined so far (empty without numba); each one's
    ``signatures`` lists what it has been compiled (or loaded) for."""
    return list(_DISPATCHERS)


def twin(fn: F) -> F:
    """The interpreted twin of ``fn``: a kernel, or a plain function of the kernels' modules
    that calls kernels (a kernel without numba is a plain function)."""
    got = _TWINS.get(id(fn))
    if got is None:
        plain = getattr(fn, "py_func", fn)
        if not isinstance(plain, types.FunctionType):
            raise TypeError(f"twin: a kernel or a function, not {fn!r}")
        got = types.FunctionType(
            plain.__code__, _namespace(plain.__globals__), plain.__name__, plain.__defaults__, plain.__closure__
        )
        got.__kwdefaults__ = plain.__kwdefaults__
        got.__qualname__, got.__doc__, got.__module__ = plain.__qualname__, plain.__doc__, plain.__module__
        _TWINS[id(fn)] = got
    return cast(F, got)


def _namespace(module_globals: dict[str, Any]) -> dict[str, Any]:
    """A copy of a module's globals for its twins, every kernel in it replaced by its twin."""
    copy = _NAMESPACES.get(id(module_globals))
    if copy is None:
        copy = _NAMESPACES[id(module_globals)] = dict(module_globals)  # kept first: a module's kernels call each other
        for name, value in module_globals.items():
            if any(value is k for k in _DISPATCHERS):
                copy[name] = twin(value)
    return copy


def interpret(on: bool, on_pending: Callable[[], None] | None = None) -> None:
    """Run the twin of a kernel that has no compiled code (``on``), recording it, instead of
    compiling it; off (the default) a kernel is compiled when first called, or loaded from
    the cache. ``on_pending`` is called (in the caller's thread) when a kernel is recorded."""
    global _interpreting, _on_pending
    _interpreting, _on_pending = on, on_pending


def pending() -> list[tuple[Any, tuple]]:
    """The kernels that ran interpreted and have no compiled code yet, each with the types
    of the arguments it was first called with."""
    return [(kernel, sig) for kernel, sig in list(_PENDING.values()) if not kernel.overloads]


def ready(kernel: Any, *args: Any) -> None:
    """Compile ``kernel`` for the types of ``args`` (or load it from the cache), without
    running it: the twin flies on meanwhile. ``args`` may be numba types (a signature)."""
    kernel.compile(tuple(a if isinstance(a, numba.types.Type) else numba.typeof(a) for a in args))


def fresh() -> None:
    """Before any kernel's first call (formation.control.tick_plan, which every compiled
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


def set_up_numba() -> None:
    """numba's own set-up, once a process: its typing and target registries (about half a
    second of Python, the most of a load from the cache), so that a later load of a kernel
    from the cache spends its time in LLVM, which releases the GIL (a live run loads the
    kernels in a thread beside its control loop: companion.compile_law). Without numba
    (or with NUMBA_DISABLE_JIT=1) nothing."""
    if not _DISPATCHERS:
        return
    from numba.core.registry import cpu_target

    cpu_target.typing_context.refresh()
    cpu_target.target_context.refresh()


def f64(a: np.ndarray) -> np.ndarray:
    """``a`` as the kernels take float arrays: C-contiguous and writable (a read-only view is
    another numba type: it would compile anew, within a flight)."""
    return np.require(a, dtype=np.float64, requirements=("C", "W"))


def i64(a: np.ndarray) -> np.ndarray:
    """``a`` as the kernels take integer arrays (:func:`f64`)."""
    return np.require(a, dtype=np.int64, requirements=("C", "W"))


def b1(a: np.ndarray) -> np.ndarray:
    """``a`` as the kernels take boolean arrays (:func:`f64`)."""
    return np.require(a, dtype=np.bool_, requirements=("C", "W"))
