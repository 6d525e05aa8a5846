"""The control law made ready for a live run, which never compiles in its own process.

A live run flies with formation.kernels.interpret on: a kernel without compiled code in
the process runs its interpreted twin (the same law, the same setpoints within a few ulp)
and is recorded. A thread of the companion (:class:`LawLoader`) has each batch of recorded
kernels compiled into numba's cache by a child (``python -m companion.compile_law
--pending``; NUMBA_CACHE_DIR, inherited, names the same cache), then loads them, without
running them: from then on they run compiled. The process only loads (a few ms a kernel,
most of it in LLVM, which releases the GIL): a compile beside the control loop would stall
it (the garbage collections a compile's allocations set off hold the GIL: ticks 57-90 ms
late, measured). The loaded code leaves about 145,000 long-lived objects, which every full
collection would walk (90 ms on an idle core, 150-220 ms measured beside two busy ones:
PX4's COM_OF_LOSS_T at 5x is 200 ms), so the loader freezes them out of the collector
(gc.freeze) after each load, as the live run does before it flies (companion.live.bundled).
How the control step itself is made ready (:func:`how`):

- LOAD: numba's cache holds it (formation.kernel_cache.ready): loaded before anything
  flies, about 0.3 s, as every warm run did;
- BACKGROUND: a first run (an empty or stale cache) would wait about half a minute for
  numba; instead a child (``python -m companion.compile_law``) compiles it into the cache
  (formation.warmup.prepare) while this process flies the twin (numba's own set-up done
  before the flight); once the child is done the loader loads it and the run flies it
  compiled. If the child fails, the run flies interpreted to its end and says so once on
  stderr;
- COMPILE: the twin costs up to TWIN_S_PER_VEHICLE a tick per vehicle (docs/benchmarks.md),
  so a fleet whose estimate exceeds TWIN_SHARE of the control period (in wall time: the
  period over the clock rate) would miss ticks interpreted: it is compiled before anything
  flies, as every first run was before. At 20 Hz in real time the twin flies up to 4
  vehicles (the static scene), at 10 Hz up to 8.

The children run below the flight's and the simulator's priority (CHILD_NICE) and in their
own session (a Ctrl-C at the terminal reaches the companion only), and end with the run
(:meth:`LawLoader.stop`, or Linux's SIGTERM when the companion dies): what one finished
stays cached, so a next run compiles only the rest.
"""

from __future__ import annotations

import gc
import importlib
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable

from companion.children import die_with_parent
from formation import kernel_cache, kernels, warmup

LOAD, BACKGROUND, COMPILE = "load", "background", "compile"
TWIN_S_PER_VEHICLE = 0.006  # the twin's dearest control step per vehicle, as measured live beside the compile
TWIN_SHARE = 0.5  # of the control period: the rest for the links, the simulator and the machine's noise
CHILD_NICE = 10
KERNEL = "control_tick"  # the control step's kernel (formation.kernels.step): its cache is what a run needs
COMMAND = (sys.executable, "-m", "companion.compile_law")
PENDING_COMMAND = (*COMMAND, "--pending")
NOTICE = "companion: compiling the control step (once after an install or an update, about half a minute)"


def how(cache_ready: bool, n_vehicles: int, period_s: float) -> str:
    """How a live run makes its control step ready: LOAD it now (the cache holds it),
    compile it in the BACKGROUND while the twin flies, or COMPILE it now (a twin of
    ``n_vehicles`` would not keep the control period of ``period_s`` wall seconds)."""
    if cache_ready:
        return LOAD
    return BACKGROUND if n_vehicles * TWIN_S_PER_VEHICLE <= TWIN_SHARE * period_s else COMPILE


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def make_ready(n_vehicles: int, period_s: float) -> LawLoader | None:
    """The control law ready to fly (:func:`how`) for a run to stop when it ends; None
    without compiled kernels (no numba, NUMBA_DISABLE_JIT: nothing to make ready)."""
    if not kernels.dispatchers():
        return None
    way = how(kernel_cache.ready(KERNEL), n_vehicles, period_s)
    if way == BACKGROUND:
        _say(f"{NOTICE}, in the background: flying it interpreted until then")
        return LawLoader(COMMAND)
    if way == COMPILE:
        _say(f"{NOTICE}, before anything flies: {n_vehicles} vehicles are too many to fly it interpreted meanwhile")
    warmup.prepare(flight=False)
    return LawLoader(None)


class LawLoader:
    """Interpretation on for the run, and the thread that makes ready what ran interpreted:
    first the control step, compiled by ``command``'s child (None: none, it is loaded), then
    the other kernels as they are recorded, each batch compiled by a child (PENDING_COMMAND)
    and then loaded, so that this process never compiles. ``say``: the lines for the user
    (stderr)."""

    def __init__(self, command: tuple[str, ...] | None, say: Callable[[str], None] = _say) -> None:
        self.say = say
        self.started = time.monotonic()
        self.compiled_after_s: float | None = None  # when the child's compiled control step took over
        self.proc: subprocess.Popen | None = None  # the child compiling now
        self._wake = threading.Event()
        self._lock = threading.Lock()
        self._stopped = False
        kernels.fresh()  # a stale cache dropped here, before a child looks at it
        kernels.interpret(True, self._wake.set)
        if command is not None:
            self.proc = _child(command)
            kernels.set_up_numba()  # now, not beside the control loop when the kernels are loaded
        self._thread = threading.Thread(target=self._run, name="law-loader", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        if self.proc is not None and not self._step_compiled():
            return
        failed: set[int] = set()
        while True:
            self._wake.wait()
            if self._stopped:
                return
            self._wake.clear()
            batch = [(kernel, sig) for kernel, sig in kernels.pending() if id(kernel) not in failed]
            if not batch:
                continue
            names = [(k.py_func.__module__, k.py_func.__name__, sig) for k, sig in batch]
            with self._lock:  # a child started after stop() read self.proc would compile on
                if self._stopped:
                    return
                self.proc = _child(PENDING_COMMAND)
            _, err = self.proc.communicate(pickle.dumps(names))
            code = self.proc.returncode
            if self._stopped:
                return
            try:
                if code != 0:
                    raise RuntimeError(_last_line(err, code))
                for kernel, sig in batch:
                    kernels.ready(kernel, *sig)  # loaded from the cache the child wrote
                gc.freeze()  # no gc.collect() beside the flight: that is the pause freezing avoids
            except Exception as exc:  # noqa: BLE001 - their twins fly on
                failed.update(id(kernel) for kernel, _ in batch)
                listed = ", ".join(k.__name__ for k, _ in batch)
                self.say(f"companion: compiling {listed} failed ({exc}): flying them interpreted")

    def _step_compiled(self) -> bool:
        """Wait for the control step's child; then load the compiled control step, or say why not."""
        assert self.proc is not None
        _, err = self.proc.communicate()
        code = self.proc.returncode
        if self._stopped and code == -signal.SIGTERM:
            return False
        if code != 0 or not kernel_cache.ready(KERNEL):
            why = _last_line(err, code) if code else "its cache was not written"
            self.say(f"companion: compiling the control step failed ({why}): flying it interpreted to the end")
            return False
        try:
            warmup.prepare(flight=False)  # loaded from the cache the child wrote
            gc.freeze()
        except Exception as exc:  # noqa: BLE001 - the twin flies on, whatever the load did
            self.say(f"companion: loading the compiled control step failed ({exc}): flying it interpreted to the end")
            return False
        self.compiled_after_s = time.monotonic() - self.started
        self.say(f"companion: the control step is compiled ({self.compiled_after_s:.0f} s): flying it compiled")
        return True

    def stop(self) -> None:
        """The run is over: end the child if it still compiles, and the thread; interpretation off."""
        with self._lock:
            self._stopped = True
            proc = self.proc
        self._wake.set()
        if proc is not None and proc.poll() is None:
            proc.terminate()
        self._thread.join()
        kernels.interpret(False)


def _child(command: tuple[str, ...]) -> subprocess.Popen:
    """A compiling child, in its own session: a Ctrl-C at the terminal reaches the companion
    only, which stops it (it asks for the companion's death signal itself: :func:`main`)."""
    return subprocess.Popen(
        command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )


def _last_line(err: bytes, code: int) -> str:
    lines = err.decode(errors="replace").strip().splitlines()
    return lines[-1] if lines else f"exit {code}"


def main() -> int:
    """The child, below the flight's priority: the control step compiled into numba's cache,
    or with ``--pending`` the kernels (module, name, signature) pickled on its stdin. It ends
    with the companion's thread that started it (Linux's PR_SET_PDEATHSIG, asked here, not
    in a preexec_fn: the companion has threads when it starts one)."""
    end_with_parent = die_with_parent(os.getppid())
    if end_with_parent is not None:
        end_with_parent()
    try:
        os.nice(CHILD_NICE)
    except (AttributeError, OSError):  # no nice (Windows) or not allowed: compile at the same priority
        pass
    if "--pending" not in sys.argv[1:]:
        warmup.prepare(flight=False)
        return 0
    kernels.fresh()
    for module, name, sig in pickle.load(sys.stdin.buffer):
        kernels.ready(getattr(importlib.import_module(module), name), *sig)
    return 0


if __name__ == "__main__":
    sys.exit(main())
