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

LOCAL_HOSTS = {"127.0.0.1", "localhost", "::1"}
MAX_VIEWERS_DEFAULT = 32
MESSAGE_RATE = 200.0  # messages per second a viewer may send (a drag at 60 Hz, typing, the camera)
MESSAGE_BURST = 400.0  # ... and in one burst
FLOOD_SECONDS = 2.0  # over the rate for this long: disconnected


def new_presenter_key() -> str:
    """A key to read out in the lecture hall: 8 characters from an unambiguous alphabet."""
    alphabet = "abcdefghjkmnpqrstuvwxyz23456789"
    return "".join(secrets.choice(alphabet) for _ in range(8))


class Budget:
    """A token bucket of MESSAGE_RATE messages a second (MESSAGE_BURST at once)."""

    def __init__(self, rate: float = MESSAGE_RATE, burst: float = MESSAGE_BURST) -> None:
        self.rate, self.burst = rate, burst
        self.tokens, self.stamp = burst, time.monotonic()
        self.over_since: float | None = None
        self.dropped = 0

    def take(self) -> str:
        """ "ok", "drop" (over budget), or "flood": the bucket has stayed below half full for
        FLOOD_SECONDS (a sender that calms down refills it; a flood keeps it near empty)."""
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        verdict = "ok"
        if self.tokens >= 1.0:
            self.tokens -= 1.0
        else:
            self.dropped += 1
            verdict = "drop"
        if self.tokens > 0.5 * self.burst:
            self.over_since = None
        elif self.over_since is None:
            self.over_since = now
        elif now - self.over_since >= FLOOD_SECONDS:
            return "flood"
        return verdict


def install_flood_guard() -> None:
    """Budget every viewer's incoming messages where viser reads them off the socket.

    viser 1.1.1 (pinned) reads each connection with one module-level function, which
    deserialises every frame and makes two tasks of it before any callback could refuse it: a
    flood would starve the event loop every viewer shares. This replaces it with the same loop
    behind a Budget: frames over budget are dropped unread, and a connection that stays over
    budget for FLOOD_SECONDS is closed. Idempotent; process-wide (every viser server here)."""
    from viser.infra import _infra

    if getattr(_infra._message_consumer, "budgeted", False):
        return

    async def budgeted_consumer(websocket, handle_message, message_class) -> None:
        budget = Budget()
        while True:
            raw = await websocket.recv()
            verdict = budget.take()
            if verdict == "flood":
                await websocket.close(1008, "too many messages")
                return
            if verdict == "ok":
                assert isinstance(raw, bytes)
                handle_message(message_class.deserialize(raw))

    budgeted_consumer.budgeted = True
    _infra._message_consumer = budgeted_consumer


class Access:
    """Roles, the viewer cap and the per-viewer message budget (thread-safe)."""

    def __init__(self, host: str, presenter_key: str | None = None, open_access: bool = False,
                 max_viewers: int = MAX_VIEWERS_DEFAULT) -> None:  # fmt: skip
        self.everyone_steers = host in LOCAL_HOSTS or open_access
        self.presenter_key = None if self.everyone_steers else (presenter_key or new_presenter_key())
        self.max_viewers = max_viewers
        self._presenters: set[int] = set()
        self._viewers: set[int] = set()
        self._lock = threading.Lock()
        install_flood_guard()

    def admit(self, client_id: int) -> bool:
        """A new viewer; False when the hall is full (the caller turns it away)."""
        with self._lock:
            if len(self._viewers) >= self.max_viewers:
                return False
            self._viewers.add(client_id)
            return True

    def forget(self, client_id: int) -> None:
        with self._lock:
            self._viewers.discard(client_id)
            self._presenters.discard(client_id)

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
