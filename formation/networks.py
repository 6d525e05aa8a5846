"""MAVLink networks of a large fleet: blocks of at most 254 vehicles, each its own id space.

A MAVLink system id is one byte and 255 is the ground station's, so one network (a
radio, a subnet, one simulator process) carries at most :data:`MAX_SYSTEMS` vehicles.
A mission of more vehicles that names no network, connection or system id is split
into the fewest networks that hold it, as evenly as possible, keeping each group whole
where the sizes allow (a group is split only when no group boundary fits). Pure
standard library; the mission schema (formation/mission.py) calls it.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from itertools import accumulate

MAX_SYSTEMS = 254  # ids 1..254 (255 is the ground station's)
AUTO_NAME = "net{}"  # names of the networks assigned to a mission (net1, net2, ...)


def block_ends(group_sizes: Sequence[int], cap: int = MAX_SYSTEMS) -> list[int]:
    """End indices (exclusive, in vehicle order) of the networks for groups of these sizes.

    The number of networks is ceil(N / cap); each end is the group boundary nearest to
    the even share (ties: the earlier one) among those that leave every network at most
    ``cap`` vehicles, else the even share itself (splitting one group)."""
    n = sum(group_sizes)
    k = max(1, math.ceil(n / cap))
    bounds = sorted(set(accumulate(group_sizes)))
    ends, start = [], 0
    for j in range(k - 1):
        ideal = round(n * (j + 1) / k)
        lo, hi = max(start + 1, n - cap * (k - j - 1)), min(start + cap, n)
        fits = [b for b in bounds if lo <= b <= hi]
        end = min(fits, key=lambda b: (abs(b - ideal), b)) if fits else min(max(ideal, lo), hi)
        ends.append(end)
        start = end
    ends.append(n)
    return ends


def assign(group_sizes: Sequence[int], cap: int = MAX_SYSTEMS) -> list[tuple[int, int]]:
    """(network index, system id) of every vehicle, in mission order: ids 1.. within each network."""
    ends = block_ends(group_sizes, cap)
    starts = [0, *ends[:-1]]
    out = []
    for i in range(sum(group_sizes)):
        net = bisect_right(ends, i)
        out.append((net, i - starts[net] + 1))
    return out
