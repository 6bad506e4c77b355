"""How fast any one viewer may talk, and what is queued for it: a token bucket per viewer where viser
reads its socket (a flood is dropped unread, then disconnected), and a watch that drops a viewer
whose send queue stays over its bound (it stopped reading; its seat is freed)."""

from __future__ import annotations

import threading
import time

from blindgrasp.app.web import viser_private

MESSAGE_RATE = 200.0  # messages per second a viewer may send (a drag at 60 Hz, typing, the camera)
MESSAGE_BURST = 400.0  # ... and in one burst
FLOOD_SECONDS = 2.0  # over the rate for this long: disconnected
# ... or this many messages dropped unread while over it: a backlog the server reads late (a
# loaded machine) arrives in a burst that can be over in less than FLOOD_SECONDS of its time.
FLOOD_DROPS = 400
CONNECT_RATE = 5.0  # new connections a second, server-wide (a hall reconnecting after a blip: the burst)
CONNECT_BURST = 16.0
QUEUE_BOUND_BYTES = 2_000_000  # queued for one viewer (kernel send queue + write buffer) ...
QUEUE_SECONDS = 5.0  # ... for this long without falling below it: the viewer is dropped
QUEUE_POLL_S = 0.25


class Budget:
    """A token bucket of MESSAGE_RATE messages a second (MESSAGE_BURST at once)."""

    def __init__(self, rate: float = MESSAGE_RATE, burst: float = MESSAGE_BURST) -> None:
        self.rate, self.burst = rate, burst
        self.tokens, self.stamp = burst, time.monotonic()
        self.over_since: float | None = None
        self.dropped = 0
        self._dropped_over = 0  # since over_since

    def allow(self) -> bool:
        """A plain token bucket: whether one more (a connection, a key attempt) fits now."""
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True

    def take(self) -> str:
        """ "ok", "drop" (over budget), or "flood": the bucket has stayed below half full for
        FLOOD_SECONDS, or FLOOD_DROPS messages were dropped meanwhile (a sender that calms down
        refills it; a flood keeps it near empty)."""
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
            self.over_since, self._dropped_over = None, 0
        elif self.over_since is None:
            self.over_since, self._dropped_over = now, 0
        else:
            self._dropped_over += verdict == "drop"
            if now - self.over_since >= FLOOD_SECONDS or self._dropped_over >= FLOOD_DROPS:
                return "flood"
        return verdict


def install_flood_guard() -> None:
    """Budget every viewer's incoming messages where viser reads them off the socket.

    viser reads each connection with one loop, which deserialises every frame and makes two tasks
    of it before any callback could refuse it: a flood would starve the event loop every viewer
    shares. This puts the same loop behind a Budget: frames over budget are dropped unread, and a
    connection that stays over budget for FLOOD_SECONDS is closed. Idempotent; process-wide."""

    def make(_original):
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

        return budgeted_consumer

    viser_private.install_message_consumer(make)


class QueueWatch:
    """Drops a viewer whose send queue stays over the bound for the stated time (its own thread)."""

    def __init__(self, server, servers: list, bound: int = QUEUE_BOUND_BYTES, seconds: float = QUEUE_SECONDS) -> None:
        self.server, self.servers = server, servers
        self.bound, self.seconds = bound, seconds
        self._over: dict[object, float] = {}  # connection -> when its queue went over the bound
        self._dropped = 0  # viewers dropped so far: written by this watch's thread, read by anyone
        self._lock = threading.Lock()  # the count, read from other threads
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="blindgrasp-queue-watch")
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(QUEUE_POLL_S):
            now = time.monotonic()
            live = set()
            for ws in self.servers:
                try:
                    connections = list(ws.connections)
                except RuntimeError:  # changed size while read (viser's thread): read it next time
                    continue
                for connection in connections:
                    live.add(connection)
                    if viser_private.queued_bytes(connection) <= self.bound:
                        self._over.pop(connection, None)
                    elif now - self._over.setdefault(connection, now) >= self.seconds:
                        self._over.pop(connection, None)
                        with self._lock:
                            self._dropped += 1
                        viser_private.abort_connection(self.server, connection)
            for gone in [c for c in self._over if c not in live]:
                self._over.pop(gone, None)

    @property
    def dropped(self) -> int:
        """Viewers dropped for a send queue that stayed over the bound."""
        with self._lock:
            return self._dropped

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
