"""Incoming messages: one dispatch keyed by source system id.

Every message is taken by its source system id, never by the link it came on, so
several vehicles may share one link (one radio, one router). A system id heard on two
links, or from two peer addresses of one link, is two vehicles claiming one id: the
router records a :class:`DuplicateSysidError` that the runner raises. A handler that
raises costs that one message (counted, the first few logged), never the loop.
"""

from __future__ import annotations

from collections import Counter
from typing import Callable, Protocol

from companion.live.errors import DuplicateSysidError

GCS_SYSIDS_IGNORED = frozenset({255})  # other ground stations on a shared link


class Handler(Protocol):
    name: str

    def handle(self, msg) -> None: ...


class Router:
    """Dispatch table sysid -> handler (a VehicleState).

    ``unknown`` counts messages from system ids no vehicle expects (shown in hints);
    ``errors`` counts handler exceptions; ``duplicate`` is set on the first duplicate id."""

    def __init__(self, handlers: dict[int, Handler], log: Callable[[str], None] = lambda s: None,
                 own_sysid: int = 255) -> None:
        self.handlers = dict(handlers)
        self._log = log
        self._own = own_sysid
        self._origin: dict[int, tuple[str, object]] = {}
        self.unknown: Counter[int] = Counter()
        self.errors = 0
        self.duplicate: DuplicateSysidError | None = None

    def _check_origin(self, msg) -> bool:
        """False (and record the duplicate) when this sysid was first heard elsewhere."""
        if msg.compid != 1:
            return True  # cameras, companions... of a vehicle share its sysid by design
        where = (msg.link, msg.peer)
        first = self._origin.setdefault(msg.sysid, where)
        if first == where:
            return True
        if self.duplicate is None:
            name = self.handlers[msg.sysid].name
            a = first[0] + (f" from {first[1][0]}:{first[1][1]}" if first[1] else "")
            b = where[0] + (f" from {where[1][0]}:{where[1][1]}" if where[1] else "")
            self.duplicate = DuplicateSysidError(
                f"two vehicles report system id {msg.sysid} (expected for {name}): on {a} and on {b}; "
                f"give each vehicle its own id (SYSID_THISMAV / MAV_SYS_ID)")
            self._log(str(self.duplicate))
        return False

    def dispatch(self, msg) -> None:
        """Hand one message to the handler of its source system id."""
        handler = self.handlers.get(msg.sysid)
        if handler is None:
            if msg.sysid != self._own and msg.sysid not in GCS_SYSIDS_IGNORED:
                if self.unknown[msg.sysid] == 0:
                    self._log(f"messages from unexpected system id {msg.sysid} on {msg.link} (ignored)")
                self.unknown[msg.sysid] += 1
            return
        if not self._check_origin(msg):
            return
        try:
            handler.handle(msg)
        except Exception as exc:  # one bad message must not stop the loop
            self.errors += 1
            if self.errors <= 5:
                self._log(f"handler error for {msg.type} from sysid {msg.sysid}: {type(exc).__name__}: {exc}")

    def dispatch_all(self, msgs) -> None:
        for msg in msgs:
            self.dispatch(msg)
