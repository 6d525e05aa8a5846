"""The last signing timestamp sent with a key, kept beside its key file.

MAVLink 2 signing timestamps must grow per stream, and autopilots keep the last one they
accepted (ArduPilot saves it across reboots), so a companion whose host clock is behind
would be refused by them. The companion starts from max(saved + 1, host clock) and saves
the last one it sent when the run ends, in ``KEY_FILE.timestamp``: one decimal integer
(10 us units since 2015-01-01), owner read/write only, written whole or not at all. A key
from an environment variable has no file, so nothing is kept for it.
"""

from __future__ import annotations

import os
from pathlib import Path

from companion.live.errors import SigningError

SUFFIX = ".timestamp"


def stamp_path(key_file: str | os.PathLike) -> Path:
    """Where the timestamp of ``key_file`` is kept."""
    path = Path(key_file)
    return path.with_name(path.name + SUFFIX)


def load_stamp(path: Path) -> int:
    """The saved timestamp (0 when there is none yet); a one-line error if it is unreadable."""
    try:
        text = path.read_text(encoding="ascii").strip()
    except FileNotFoundError:
        return 0
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise SigningError(f"signing timestamp file {path}: cannot read ({reason})") from None
    if not text.isdigit() or int(text) >= 1 << 48:
        raise SigningError(f"signing timestamp file {path}: expected one integer below 2^48, got {text[:40]!r}")
    return int(text)


def save_stamp(path: Path, stamp_10us: int) -> None:
    """Write ``stamp_10us`` to ``path`` (mode 0600, through a temporary file and a rename)."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, f"{stamp_10us}\n".encode("ascii"))
        os.fsync(fd)
    finally:
        os.close(fd)
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)
