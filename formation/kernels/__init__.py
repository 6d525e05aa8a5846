"""The control law as numba kernels: formation.control.control_step in one call.

``control_tick`` (step.py) runs steps 1-5 of formation.control for a ``Tick`` (the plan as
the kernels take it, formation.control.tick_plan) and the control state's arrays;
``IdealFlight`` (step.py) flies the offline run of the ideal vehicle model with it, many
ticks a call (companion.offline). They are built of the kernels of field.py (eq 18's
repulsion, with an exp that vectorises; eq 7, the keep-right tilt, the smoothing and
best_heading), geometry.py (the pairs: a grid; the routes), pairwise.py (the blend weight,
the safety filter), hold.py and vehicle.py. The law is written once, here: numba compiles
it, and without numba (or with NUMBA_DISABLE_JIT=1) it runs as plain Python. Importing
this package compiles nothing and writes nothing: a kernel is compiled when first called,
and its code cached on disk then (cache=True).

This package re-exports base.py's switches, and nothing that imports the rest of
formation, so that importing any kernel never imports the plan or the mission through it.
While :func:`interpret` is on, a kernel without compiled code in this process runs its
interpreted twin (base.py: the same code as plain Python, the same results within a few
ulp, compiling nothing) and is recorded (:func:`pending`) for :func:`ready` to compile or
load without running it: a live run flies so, and on a first run another process compiles
the kernels into the cache meanwhile (companion.compile_law). formation.warmup.prepare
makes the kernels a run calls ready before it needs them. :func:`fresh` runs before any
kernel's first call (formation.control.tick_plan, which every compiled path starts from,
calls it): it drops a stale cache (formation.kernel_cache: numba does not notice a change in
another module), so that none is ever loaded, and only then enables numba's on-disk cache
(enabling it creates the cache directory).
"""

from formation.kernels.base import (
    AVAILABLE,
    dispatchers,
    fresh,
    interpret,
    pending,
    ready,
    set_up_numba,
    twin,
)

__all__ = ["AVAILABLE", "dispatchers", "fresh", "interpret", "pending", "ready", "set_up_numba", "twin"]
