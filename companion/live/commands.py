"""Commands with COMMAND_ACK, a time-out and bounded retries.

A :class:`CommandTracker` keeps every command in flight; ``poll()`` (called by the
runtime loop) resends a command whose ack is overdue (confirmation + 1), up to
``retries`` times, and resolves it on its ack. Commands of the same id to the same
vehicle (its (network, sysid): ids repeat across networks) go one at a time, because
COMMAND_ACK does not say which one it answers; the next one starts when one ends.
Time-outs are in wall seconds (an ack is a network round trip, whatever the
simulator's speed-up); the clock is injectable.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

from companion.live.errors import CommandError
from companion.live.events import short_list
from companion.live.messages import Outgoing
from companion.live.vehicle_state import VehicleState
from mavlink_wire.mavlink_enums import MavCmd, MavResult

DEFAULT_TIMEOUT_S = 1.0
DEFAULT_RETRIES = 3
IN_PROGRESS_EXTRA_S = 10.0  # an IN_PROGRESS ack extends the deadline by this much...
IN_PROGRESS_MAX_S = 30.0  # ...but a command waits at most this long (wall) after its first send
REASON_GRACE_S = 0.3  # wall seconds to wait after a refusal for the STATUSTEXT that explains it


def command_name(command: int) -> str:
    try:
        return "MAV_CMD_" + MavCmd(command).name
    except ValueError:
        return f"MAV_CMD {command}"


def result_name(result: int) -> str:
    try:
        return MavResult(result).name
    except ValueError:
        return f"result {result}"


@dataclass
class PendingCommand:
    """A command in flight; ``done`` once acked or out of retries; ``error`` on failure.

    what: a short description for messages ("arm", "mode GUIDED")."""

    vehicle: VehicleState
    message: Outgoing
    what: str
    timeout_s: float
    retries: int
    attempts: int = 0
    deadline: float = 0.0
    texts_at_start: int = 0
    started: float | None = None  # wall time of the first send
    done: bool = False
    result: int | None = None
    error: CommandError | None = None
    refused_at: float | None = None
    in_progress: bool = False

    @property
    def command(self) -> int:
        return int(self.message.fields["command"])

    @property
    def ok(self) -> bool:
        return self.done and self.error is None


class CommandTracker:
    """Commands in flight. ``send(vehicle, message)`` transmits; ``now()`` is wall seconds;
    ``delay_of(vehicle)``: wall seconds its link is measured to take there and back (link_delay.py),
    added to every try's time-out, so that an ack in a slow link's backlog is waited for, not
    taken for silence and answered with a resend (or a fallback) that arrives after it."""

    def __init__(
        self,
        send: Callable[[VehicleState, Outgoing], None],
        now: Callable[[], float],
        log: Callable[[str], None] = lambda s: None,
        delay_of: Callable[[VehicleState], float] = lambda v: 0.0,
    ) -> None:
        self._send, self._now, self._log, self._delay_of = send, now, log, delay_of
        self._active: dict[tuple, PendingCommand] = {}  # (vehicle key, command id) -> in flight
        self._queued: dict[tuple, deque[PendingCommand]] = {}  # ... -> waiting for it, in order

    def submit(
        self,
        vehicle: VehicleState,
        message: Outgoing,
        what: str | None = None,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        retries: int = DEFAULT_RETRIES,
    ) -> PendingCommand:
        """Queue a COMMAND_LONG; it is sent now unless one with the same id is in flight."""
        if message.type != "COMMAND_LONG":
            raise ValueError(f"only COMMAND_LONG is tracked, got {message.type}")
        pending = PendingCommand(vehicle, message, what or command_name(message.fields["command"]), timeout_s, retries)
        key = _key(pending)
        if key in self._active:
            self._queued.setdefault(key, deque()).append(pending)
        else:
            self._start(key, pending)
        return pending

    def _start(self, key: tuple, p: PendingCommand) -> None:
        self._active[key] = p
        p.vehicle.acks.pop(p.command, None)
        p.texts_at_start = p.vehicle.texts_seen
        self._transmit(p)

    def _transmit(self, p: PendingCommand) -> None:
        fields = dict(p.message.fields, confirmation=p.attempts & 0xFF)
        p.attempts += 1
        p.deadline = self._now() + p.timeout_s + self._delay_of(p.vehicle)
        if p.started is None:
            p.started = self._now()
        self._send(p.vehicle, replace(p.message, fields=fields))

    def _finish(self, p: PendingCommand, result: int | None, error: CommandError | None) -> None:
        p.done, p.result, p.error = True, result, error
        key = _key(p)
        if self._active.get(key) is p:
            del self._active[key]
            waiting = self._queued.get(key)
            if waiting:
                self._start(key, waiting.popleft())
            if not waiting:
                self._queued.pop(key, None)

    def poll(self) -> None:
        """Resolve acked commands, resend overdue ones, fail those out of retries."""
        now = self._now()
        for p in list(self._active.values()):
            ack = p.vehicle.acks.get(p.command)
            if ack is not None:
                if ack.result == MavResult.IN_PROGRESS:
                    p.vehicle.acks.pop(p.command, None)
                    p.deadline = min(now + IN_PROGRESS_EXTRA_S, p.started + IN_PROGRESS_MAX_S)
                    p.in_progress = True
                    continue
                if ack.result == MavResult.ACCEPTED:
                    self._finish(p, ack.result, None)
                    continue
                texts = p.vehicle.texts_since(p.texts_at_start)
                if not texts and p.refused_at is None:  # the reason often follows the ack
                    p.refused_at = now
                if texts or now - p.refused_at >= REASON_GRACE_S:
                    reason = "; ".join(texts[-2:])
                    self._finish(p, ack.result, CommandError(p.vehicle.name, p.what, result_name(ack.result), reason))
                continue
            if now >= p.deadline:
                capped = now - p.started >= IN_PROGRESS_MAX_S
                if p.attempts <= p.retries and not capped:
                    self._transmit(p)
                else:
                    reason = "; ".join(p.vehicle.texts_since(p.texts_at_start)[-2:])
                    if p.in_progress and capped:
                        reason = reason or f"still IN_PROGRESS after {IN_PROGRESS_MAX_S:g} s"
                    self._finish(
                        p,
                        None,
                        CommandError(
                            p.vehicle.name, p.what, "TIMEOUT", reason or f"no COMMAND_ACK after {p.attempts} tries"
                        ),
                    )

    def cancel_all(self, why: str = "cancelled") -> list[PendingCommand]:
        """Stop every command in flight or queued (no more resends); each ends with a
        CANCELLED CommandError. Returns them."""
        cancelled = list(self._active.values()) + [p for waiting in self._queued.values() for p in waiting]
        self._queued.clear()
        for p in cancelled:
            self._finish(p, None, CommandError(p.vehicle.name, p.what, "CANCELLED", why))
        if cancelled:
            self._log("cancelled: " + short_list(f"{p.vehicle.name} {p.what}" for p in cancelled))
        return cancelled


def _key(p: PendingCommand) -> tuple:
    return (p.vehicle.key, p.command)
