"""MAVLink 2 message signing: keys, timestamps and the check of incoming signatures.

Pure standard library (hashlib), no pymavlink, no clock: the one home that both the
companion and the simulator import, like the mission schema. The spec (mavlink.io,
"Message Signing"): a signed frame ends with link id (1 byte), timestamp (6 bytes, 10 us
units since 2015-01-01 UTC) and the first 6 bytes of SHA-256(key + frame up to and with
the timestamp). A timestamp must grow per stream (link id, system id, component id); a
new stream is accepted if it is at most one minute behind the local time.

A key file (or environment variable) holds 64 hex digits, or a passphrase whose SHA-256
is the key (what MAVProxy's ``signing setup PASSPHRASE`` and Mission Planner derive).
"""

from __future__ import annotations

import hashlib
import hmac
import os
from pathlib import Path

from mavlink_wire.errors import WireError

EPOCH_2015_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z, the zero of signing timestamps
SIGNATURE_LEN = 13  # link id + 6-byte timestamp + 6-byte signature
IFLAG_SIGNED = 0x01  # MAVLINK_IFLAG_SIGNED in the incompat_flags byte
NEW_STREAM_WINDOW = 6_000_000  # 60 s in 10 us units: how far behind a new stream may start
_V2_MAGIC = 0xFD
_V2_HEADER_LEN = 10


class SigningKeyError(WireError):
    """A key file or variable is missing, unreadable or empty (one-line message)."""


def key_from_text(text: str, what: str) -> bytes:
    """The 32-byte key from 64 hex digits, else from the passphrase (SHA-256 of it)."""
    body = text.strip()
    if not body:
        raise SigningKeyError(f"{what}: empty (expected 64 hex digits or a passphrase)")
    if len(body) == 64:
        try:
            return bytes.fromhex(body)
        except ValueError:
            pass
    return hashlib.sha256(body.encode("utf-8")).digest()  # MAVProxy: sha256(passphrase.encode('ascii'))


def load_key(path: str | os.PathLike) -> bytes:
    """Read a key file (first line only; a trailing newline is not part of a passphrase)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise SigningKeyError(f"signing key file {path}: cannot read ({reason})") from None
    lines = text.splitlines()
    return key_from_text(lines[0] if lines else "", f"signing key file {path}")


def key_from_env(name: str, environ: dict[str, str] | None = None) -> bytes:
    value = (os.environ if environ is None else environ).get(name)
    if value is None:
        raise SigningKeyError(f"signing key variable {name}: not set")
    return key_from_text(value, f"signing key variable {name}")


def key_id(key: bytes) -> str:
    """A short fingerprint to tell keys apart in logs (never the key itself)."""
    return hashlib.sha256(b"key-id" + key).hexdigest()[:8]


def timestamp_10us(unix_s: float) -> int:
    """A signing timestamp (10 us units since 2015-01-01) from a Unix time."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * 100_000))


def is_signed(frame: bytes) -> bool:
    """Does this MAVLink frame carry a signature (MAVLink 2 with the signed flag)?"""
    return len(frame) > _V2_HEADER_LEN + 2 + SIGNATURE_LEN and frame[0] == _V2_MAGIC and bool(frame[2] & IFLAG_SIGNED)


def signature_ok(key: bytes, frame: bytes) -> bool:
    """Is the 6-byte signature the one ``key`` gives this frame? (compared in constant time: how
    long a refusal takes tells a forger nothing of how many leading bytes it got right)"""
    return hmac.compare_digest(hashlib.sha256(key + bytes(frame[:-6])).digest()[:6], bytes(frame[-6:]))


class SignatureCheck:
    """Verdict on each incoming frame: "signed", "unsigned", "bad_signature" or "replayed".

    Per stream (link id, sysid, compid), within a ``scope`` (a system-id space: the mission
    network a link is on; None: one space for all, where system ids are unique), the newest
    accepted timestamp is kept and only raised by a frame whose signature is right, so a
    forged frame with a far-future timestamp cannot lock the genuine stream out (pymavlink's
    own check stores the timestamp before it checks the signature)."""

    def __init__(self, key: bytes) -> None:
        if len(key) != 32:
            raise SigningKeyError(f"a signing key has 32 bytes, got {len(key)}")
        self.key = key
        self.streams: dict[tuple[str | None, int, int, int], int] = {}
        self.signers: set[tuple[str | None, int]] = set()  # (scope, sysid) heard signing right, on any link

    def verdict(self, frame: bytes, now_10us: int, scope: str | None = None) -> str:
        if not is_signed(frame):
            return "unsigned"
        if not signature_ok(self.key, frame):
            return "bad_signature"
        stamp = int.from_bytes(frame[-12:-6], "little")
        stream = (scope, frame[-13], frame[5], frame[6])
        last = self.streams.get(stream)
        if (stamp <= last) if last is not None else (stamp + NEW_STREAM_WINDOW < now_10us):
            return "replayed"
        self.streams[stream] = stamp
        self.signers.add((scope, frame[5]))
        return "signed"
