"""Who may steer, how many may watch, and how fast any one viewer may talk.

On loopback (the default) everyone steers. On any other address only presenters steer: a viewer
becomes one by entering the presenter key the server printed at start; everyone else is a
spectator, who sees everything live but whose drags, clicks and edits change nothing. `--open`
lets everyone steer there too. Every viewer's messages are rate-limited, and a viewer that keeps
flooding is disconnected, so that no one viewer can slow the simulation or the others.
"""

from __future__ import annotations

import hmac
import secrets
import threading
import time
from dataclasses import dataclass, field

LOCAL_HOSTS = {"127.0.0.1", "localhost", "::1"}
MAX_VIEWERS_DEFAULT = 32
MESSAGE_RATE = 200.0  # messages per second a viewer may send (a drag at 60 Hz, typing, the camera)
MESSAGE_BURST = 400.0  # ... and in one burst
FLOOD_SECONDS = 2.0  # over the rate for this long: disconnected


def new_presenter_key() -> str:
    """A key to read out in the lecture hall: 8 characters from an unambiguous alphabet."""
    alphabet = "abcdefghjkmnpqrstuvwxyz23456789"
    return "".join(secrets.choice(alphabet) for _ in range(8))


@dataclass
class _Bucket:
    tokens: float = MESSAGE_BURST
    stamp: float = field(default_factory=time.monotonic)
    flooding_since: float | None = None
    dropped: int = 0


class Access:
    """Roles, the viewer cap and the per-viewer message budget (thread-safe)."""

    def __init__(self, host: str, presenter_key: str | None = None, open_access: bool = False,
                 max_viewers: int = MAX_VIEWERS_DEFAULT) -> None:  # fmt: skip
        self.everyone_steers = host in LOCAL_HOSTS or open_access
        self.presenter_key = None if self.everyone_steers else (presenter_key or new_presenter_key())
        self.max_viewers = max_viewers
        self._presenters: set[int] = set()
        self._viewers: set[int] = set()
        self._buckets: dict[int, _Bucket] = {}
        self._lock = threading.Lock()

    def admit(self, client_id: int) -> bool:
        """A new viewer; False when the hall is full (the caller turns it away)."""
        with self._lock:
            if len(self._viewers) >= self.max_viewers:
                return False
            self._viewers.add(client_id)
            self._buckets[client_id] = _Bucket()
            return True

    def forget(self, client_id: int) -> None:
        with self._lock:
            self._viewers.discard(client_id)
            self._presenters.discard(client_id)
            self._buckets.pop(client_id, None)

    @property
    def viewers(self) -> int:
        with self._lock:
            return len(self._viewers)

    def can_steer(self, client_id: int | None) -> bool:
        if client_id is None:
            return False
        if self.everyone_steers:
            return True
        with self._lock:
            return client_id in self._presenters

    def promote(self, client_id: int, key: str) -> bool:
        """Make a viewer a presenter if `key` is the presenter key (compared in constant time)."""
        if self.everyone_steers:
            return True
        if not hmac.compare_digest(key.strip().encode(), self.presenter_key.encode()):
            return False
        with self._lock:
            self._presenters.add(client_id)
        return True

    def allow(self, client_id: int | None) -> str:
        """Spend one message of this viewer's budget: "ok", "drop" (over budget) or "flood"
        (over budget for FLOOD_SECONDS: disconnect it)."""
        if client_id is None:
            return "ok"
        now = time.monotonic()
        with self._lock:
            bucket = self._buckets.get(client_id)
            if bucket is None:
                return "drop"
            bucket.tokens = min(MESSAGE_BURST, bucket.tokens + (now - bucket.stamp) * MESSAGE_RATE)
            bucket.stamp = now
            if bucket.tokens >= 1.0:
                bucket.tokens -= 1.0
                bucket.flooding_since = None
                return "ok"
            bucket.dropped += 1
            if bucket.flooding_since is None:
                bucket.flooding_since = now
            return "flood" if now - bucket.flooding_since >= FLOOD_SECONDS else "drop"

    def dropped(self, client_id: int) -> int:
        with self._lock:
            bucket = self._buckets.get(client_id)
            return bucket.dropped if bucket else 0
