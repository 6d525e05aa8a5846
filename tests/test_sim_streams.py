"""The stream table skips a message id no slot has due, and finds every due slot as a full scan does."""

from __future__ import annotations

import math
import random

import numpy as np

from mavlink_wire.mavlink_enums import MsgId
from sim_bridge.navigation import NAV_DEFAULTS, send_time_s
from sim_bridge.streams import StreamTable


def _scan(table: StreamTable, t_s: float) -> dict:
    """due_stamped as a scan of every message id (its skip bounds forgotten)."""
    table._earliest_s = dict.fromkeys(table._earliest_s, -math.inf)
    return table.due_stamped(t_s)


def test_skipping_streams_not_due_finds_what_a_full_scan_finds():
    rng = random.Random(4)
    nav = NAV_DEFAULTS["px4"]  # a send grid (quantum and lead), as the PX4 personality streams
    tables = [StreamTable("px4", lambda t: send_time_s(nav, t)) for _ in range(2)]
    ids = [MsgId.GLOBAL_POSITION_INT, MsgId.ATTITUDE, MsgId.HEARTBEAT, MsgId.SYS_STATUS]
    seen = 0
    for k in range(3000):
        t = k * 0.004
        op = rng.random()
        for table in tables:  # the same changes to both
            if k % 500 == 0:
                table.add_slots([k % 7, 3], t)
            elif op < 0.01:
                table.free(random.Random(k).randrange(len(table)))
            elif op < 0.03:
                pick = random.Random(k)
                hz = pick.choice([0.0, 0.5, 10.0, 50.0])
                table.set_rate_hz(pick.randrange(len(table)), pick.choice(ids), hz, t)
        fast, full = tables[0].due_stamped(t), _scan(tables[1], t)
        assert fast.keys() == full.keys(), k
        for mid in fast:
            for a, b in zip(fast[mid], full[mid]):
                np.testing.assert_array_equal(a, b)
        seen += sum(len(slots) for slots, _ in fast.values())
    assert seen > 1000  # streams were due (not a vacuous comparison)
    skipped = [mid for mid, t in tables[0]._earliest_s.items() if t == math.inf]
    assert skipped  # some streams are off in every slot: not scanned per tick
