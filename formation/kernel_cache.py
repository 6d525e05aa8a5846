"""numba's on-disk cache of formation.kernels: dropped when stale, and whether it is ready.

numba's cache notices a change of a kernel's own file only, not of another module's
kernel it calls (numba/numba#1833), nor a change of the constants it compiles in, so the
kernels' caches are dropped whenever a file of the package or one of CONSTANTS_FROM
changed (:func:`drop_stale`, run by formation.kernels before a kernel's first call).
:func:`ready` says whether that first call will load the cache or compile (about half a
minute of CPU: docs/benchmarks.md), so that a command line can say so first, or a live
run have them compiled in another process while it flies (companion.compile_law). The
cache is where numba puts it (:func:`cache_dir`: NUMBA_CACHE_DIR when set, else the
package's __pycache__, else the user's cache directory for a read-only install), asked of
numba itself, whose import (a fraction of a second) is not the compilation.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

KERNELS = Path(__file__).resolve().parent / "kernels"
STAMP_NAME = "kernels-sources.sha256"
CONSTANTS_FROM = ("pairs.py", "routes.py")  # modules whose constants the kernels compile in


def _probe() -> None:
    """Stands for a kernel when numba's cache locators are asked where the package's cache is."""


def cache_dir() -> Path | None:
    """The directory numba caches the kernels in, by numba's own rules (the first of its
    locators that accepts the package's files); None without numba."""
    try:
        from numba.core import caching
    except ImportError:
        return None
    source = str(KERNELS / "step.py")
    for locator in (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator, caching.UserWideCacheLocator):
        found = locator.from_function(_probe, source)
        if found is not None:
            return Path(found.get_cache_path())
    return None


def _digest() -> str:
    sources = [*sorted(KERNELS.glob("*.py")), *(KERNELS.parent / name for name in CONSTANTS_FROM)]
    return hashlib.sha256(b"".join(f.read_bytes() for f in sources)).hexdigest()


def _stamped(cache: Path) -> bool:
    try:
        stamp = cache / STAMP_NAME
        return stamp.exists() and stamp.read_text() == _digest()
    except OSError:
        return False


def ready(kernel: str = "*") -> bool:
    """Whether the cache holds compiled kernels of the current sources (True without numba:
    nothing is compiled then): any of step.py's, or its ``kernel`` (a compile cut short
    leaves the caches of the callees it finished, not the caller's)."""
    cache = cache_dir()
    return cache is None or (_stamped(cache) and any(cache.glob(f"step.{kernel}-*.nbi")))


def drop_stale() -> None:
    """Remove the kernels' cache files when their sources changed since they were written."""
    cache = cache_dir()
    if cache is None or _stamped(cache):
        return
    try:
        for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            f.unlink()
        cache.mkdir(parents=True, exist_ok=True)
        (cache / STAMP_NAME).write_text(_digest())
    except OSError:  # a cache numba cannot write either: it compiles in memory
        pass
