"""MAVLink 2 signing state of the simulated vehicles (keys, stream timestamps, policy).

Each vehicle is an autopilot of its own: its key (``--signing-key`` for all at start, or
one set later by SETUP_SIGNING), its table of stream timestamps, and whether it drops
unsigned messages: with ``--require-signing``, and, as ArduPilot and PX4 do, from the
moment a key is set over MAVLink. Wrongly signed and replayed messages are always dropped
by a vehicle that has a key. The checks are mavlink_wire.signing's, shared with the companion.
"""

from __future__ import annotations

import time

from mavlink_wire.signing import SignatureCheck, key_id, timestamp_10us


class VehicleSigning:
    """Keys and checks of every vehicle, by sysid; ``verdict`` judges one incoming frame. While no vehicle has a
    key (``active`` false) every message is unsigned and accepted, and nothing is signed."""

    def __init__(self, sysids: list[int], key: bytes | None = None, require: bool = False, wall_unix=time.time) -> None:
        self._wall_unix = wall_unix
        self.require: dict[int, bool] = {s: require and key is not None for s in sysids}
        self.checks: dict[int, SignatureCheck | None] = {s: SignatureCheck(key) if key else None for s in sysids}
        self.active = any(c is not None for c in self.checks.values())  # does any vehicle sign (and check)?

    def key(self, sysid: int) -> bytes | None:
        check = self.checks.get(sysid)
        return check.key if check is not None else None

    def now_10us(self) -> int:
        return timestamp_10us(self._wall_unix())

    def verdict(self, sysid: int, frame: bytes) -> str:
        """ "signed", "unsigned", "bad_signature" or "replayed" for vehicle ``sysid``
        ("unsigned" also when it has no key: then nothing is checked)."""
        check = self.checks.get(sysid)
        return "unsigned" if check is None else check.verdict(frame, self.now_10us())

    def accepts(self, sysid: int, verdict: str) -> bool:
        if verdict == "unsigned":
            return not self.require.get(sysid, False)
        return verdict == "signed"

    def set_key(self, sysid: int, key: bytes, initial_10us: int) -> None:
        """SETUP_SIGNING: a new key (signing required from now on); all zeros: signing off."""
        if not any(key) and initial_10us == 0:
            self.checks[sysid], self.require[sysid] = None, False
        else:
            self.checks[sysid], self.require[sysid] = SignatureCheck(bytes(key)), True
        self.active = any(c is not None for c in self.checks.values())

    def summary(self) -> dict[int, str | None]:
        """Per sysid the key's fingerprint (None: not signing), for the report."""
        return {s: key_id(c.key) if c is not None else None for s, c in self.checks.items()}
