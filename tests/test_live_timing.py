"""summary.json's timing: the kernel's share of the companion's CPU is counted apart."""

import gc
import os

from companion.live.timing import PhaseTiming


def test_the_kernel_cpu_of_a_phase_is_counted_and_is_part_of_its_cpu():
    timing = PhaseTiming()
    timing.start([], 0)
    fd = os.open(os.devnull, os.O_WRONLY)
    try:
        for _ in range(500_000):  # system calls: their time is the kernel's
            os.write(fd, b"x" * 64)
    finally:
        os.close(fd)
    timing.stop([], 0)
    report = timing.report(1)
    # a system call's entry and exit alone cost over 0.1 us on any current x86 or ARM kernel
    # (about 0.35 us a write here), so 500,000 writes are at least 50 ms of kernel time; os.times
    # counts in clock ticks (10 ms), so the kernel's share exceeds the whole by at most one tick
    assert report["formation_kernel_cpu_s"] >= 0.05
    assert report["formation_kernel_cpu_s"] <= report["formation_cpu_s"] + 0.01


def test_a_full_collection_within_the_phase_is_counted_with_its_pause():
    timing = PhaseTiming()
    timing.start([], 0)
    gc.collect()  # a full collection (generation 2), as the collector runs one by itself
    timing.stop([], 0)
    gc.collect()  # after the phase: not counted
    figures = timing.report(1)["gc"]
    assert figures["full_collections"] == 1 and figures["pause_max_ms"] > 0
    assert figures["tracked_objects"] == timing.gc_tracked > 0
