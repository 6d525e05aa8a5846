"""numba's on-disk cache of formation.kernels, looked at without importing numba.

numba's cache notices a change of a kernel's own file only, not of another module's
kernel it calls (numba/numba#1833), nor a change of the constants it compiles in, so the
kernels' caches are dropped whenever a file of the package or one of CONSTANTS_FROM
changed (:func:`drop_stale`, run by formation.kernels on import). :func:`ready` says
whether that import will load the cache or compile (about a minute of CPU), so that a
command line can say so first.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

KERNELS = Path(__file__).resolve().parent / "kernels"
CACHE = KERNELS / "__pycache__"
STAMP = CACHE / "kernels-sources.sha256"
CONSTANTS_FROM = ("pairs.py", "routes.py", "safety.py")  # modules whose constants the kernels compile in


def _digest() -> str:
    sources = [*sorted(KERNELS.glob("*.py")), *(KERNELS.parent / name for name in CONSTANTS_FROM)]
    return hashlib.sha256(b"".join(f.read_bytes() for f in sources)).hexdigest()


def _stamped() -> bool:
    try:
        return STAMP.exists() and STAMP.read_text() == _digest()
    except OSError:
        return False


def ready() -> bool:
    """Whether the cache holds compiled kernels of the current sources."""
    return _stamped() and any(CACHE.glob("step.*.nbi"))


def drop_stale() -> None:
    """Remove the kernels' cache files when their sources changed since they were written."""
    if _stamped():
        return
    try:
        for f in [*CACHE.glob("*.nbi"), *CACHE.glob("*.nbc")]:
            f.unlink()
        CACHE.mkdir(exist_ok=True)
        STAMP.write_text(_digest())
    except OSError:  # a read-only install: its sources do not change either
        pass
