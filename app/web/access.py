"""Who may steer, how many may watch, how fast any one viewer may talk, and who may connect.

On loopback (the default) everyone steers. On any other address only presenters steer: a viewer
becomes one by entering the presenter key the server printed at start; everyone else is a
spectator, who sees everything live but whose drags, clicks and edits change nothing. `--open`
lets everyone steer there too. Every viewer's messages are rate-limited, and a viewer that keeps
flooding is disconnected, so that no one viewer can slow the simulation or the others.

Who may connect at all: a browser's websocket carries the Origin of the page that opened it, and
only pages of this server (and the origins given with --allow-origin) are let in, on loopback
too (any web page the user has open could otherwise steer and read the local server); new
connections are rate-limited server-wide; a viewer that stops reading is dropped when what is
queued for it stays over QUEUE_BOUND_BYTES for QUEUE_SECONDS, which frees its seat. Presenter
keys are at least KEY_MIN characters, and guessing one is slow: KEY_GAP_S between a viewer's
attempts, KEY_RATE attempts a second server-wide, and KEY_TRIES failures disconnect.

A presenter can hand the controls to one student (`let_steer`, as MuJoCo Studio hands over
control) and take them back (`take_back`) at once: from then on that viewer's next message is
refused like any spectator's. The student steers as a presenter does, but cannot hand control
on; one who disconnects loses it. Each viewer has a short name (NAME_MAX characters, printable;
"viewer N" until they set one) by which the presenter picks them.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
import socket
import threading
import time
from urllib.parse import urlsplit

from blindgrasp.app.web import viser_private
from blindgrasp.control.errors import ConfigError

LOCAL_HOSTS = {"127.0.0.1", "localhost", "::1"}
MAX_VIEWERS_DEFAULT = 32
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
KEY_MIN, KEY_MAX = 8, 64  # presenter key length [characters]
KEY_GAP_S = 1.0  # between one viewer's attempts
KEY_RATE, KEY_BURST = 1.0, 5.0  # attempts a second server-wide (and in one burst)
KEY_TRIES = 3  # failed attempts: disconnected
NAME_MAX = 24  # characters of a viewer's name (a list entry on a phone's panel)


class OriginError(ConfigError):
    """An --allow-origin that is not scheme://host[:port]."""


def check_presenter_key(key: str) -> str:
    """A presenter key chosen by the user: KEY_MIN to KEY_MAX printable characters, not all blank."""
    if not (KEY_MIN <= len(key) <= KEY_MAX and key.isprintable() and not key.isspace()):
        raise ConfigError(f"a presenter key is {KEY_MIN} to {KEY_MAX} printable characters (got {len(key)})")
    return key


def check_viewer_name(text: str) -> str:
    """A viewer's name, stripped: 1 to NAME_MAX printable characters (ValueError says why not).
    It is shown escaped (app/web/panel/presenter.py): printable is not harmless."""
    if not isinstance(text, str):
        raise ValueError("a name is text")
    name = text.strip()
    if not name:
        raise ValueError("a name needs at least one character")
    if len(name) > NAME_MAX:
        raise ValueError(f"a name is at most {NAME_MAX} characters (got {len(name)})")
    if not name.isprintable():
        raise ValueError("a name is printable characters only")
    return name


def parse_origin(text: str) -> str:
    """An origin as browsers send it: scheme://host[:port], lower case, no default port."""
    try:
        parts = urlsplit(text.strip())
        port = parts.port
    except ValueError:
        parts, port = None, None
    if (
        parts is None
        or parts.scheme not in ("http", "https")
        or not parts.hostname
        or parts.path not in ("", "/")
        or parts.query
        or parts.fragment
        or parts.username
        or len(text) > 255
    ):
        raise OriginError(f"--allow-origin {text[:80]!r}: give an origin as http://host[:port] or https://host[:port]")
    host = f"[{parts.hostname}]" if ":" in parts.hostname else parts.hostname
    default = {"http": 80, "https": 443}[parts.scheme]
    return f"{parts.scheme}://{host}" + (f":{port}" if port not in (None, default) else "")


def _names_this_machine(hostname: str) -> bool:
    """A Host header's name that cannot be someone else's DNS name pointing here (rebinding): an
    address, localhost, or this machine's own name."""
    try:
        ipaddress.ip_address(hostname.strip("[]"))
        return True
    except ValueError:
        pass
    own = socket.gethostname().lower()
    return hostname in ("localhost", own, f"{own}.local")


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


class Access:
    """Roles, the viewer cap, the per-viewer message budget, origins, presenter key attempts and the
    send-queue bound (thread-safe)."""

    def __init__(
        self,
        host: str,
        presenter_key: str | None = None,
        open_access: bool = False,
        max_viewers: int = MAX_VIEWERS_DEFAULT,
        allow_origins: tuple[str, ...] = (),
        queue_bound: int = QUEUE_BOUND_BYTES,
        queue_seconds: float = QUEUE_SECONDS,
    ) -> None:
        self.everyone_steers = host in LOCAL_HOSTS or open_access
        if presenter_key is not None:
            check_presenter_key(presenter_key)
        self.presenter_key = None if self.everyone_steers else (presenter_key or new_presenter_key())
        self.max_viewers = max_viewers
        self.allow_origins = frozenset(parse_origin(o) for o in allow_origins)
        self.queue_bound, self.queue_seconds = queue_bound, queue_seconds
        self.refused_origins = 0
        self.refused_connections = 0  # over the connection rate
        self.dropped_stalled = 0
        self._connects = Budget(CONNECT_RATE, CONNECT_BURST)
        self._keys = Budget(KEY_RATE, KEY_BURST)
        self._key_tries: dict[int, tuple[int, float]] = {}  # client id -> (failures, time of the last attempt)
        self._presenters: set[int] = set()
        self._viewers: set[int] = set()
        self._names: dict[int, str] = {}
        self._joined = 0  # viewers admitted so far: the default names' numbers
        self._student: int | None = None  # the viewer a presenter let steer
        self.roster_version = 0  # changes whenever a viewer comes, goes, is renamed or steers
        self._lock = threading.Lock()
        install_flood_guard()

    # -- the handshake (viser's event loop) --------------------------------------------------------
    def origin_allowed(self, origin: str | None, host_header: str | None) -> bool:
        """Only pages of this server and the --allow-origin ones. No Origin at all is not a
        browser (every browser sends it on a websocket): such a client could forge any header."""
        if origin is None:
            return True
        origin = origin.strip().lower()
        if origin in self.allow_origins:
            return True
        host = (host_header or "").strip().lower()
        try:
            name = urlsplit(f"//{host}").hostname
        except ValueError:
            return False
        return bool(name) and _names_this_machine(name) and origin in (f"http://{host}", f"https://{host}")

    def check_handshake(self, connection, request) -> tuple[int, str] | None:
        """None (go on), or the HTTP status and text that refuse a websocket handshake."""
        if not self.origin_allowed(request.headers.get("Origin"), request.headers.get("Host")):
            self.refused_origins += 1
            return 403, "blindgrasp: this page's origin may not connect (see serve --allow-origin)"
        with self._lock:
            allowed = self._connects.allow()
        if not allowed:
            self.refused_connections += 1
            return 503, "blindgrasp: too many new connections; try again in a moment"
        return None

    # -- viewers -------------------------------------------------------------------------------------
    def admit(self, client_id: int) -> bool:
        """A new viewer; False when the hall is full (the caller turns it away)."""
        with self._lock:
            if len(self._viewers) >= self.max_viewers:
                return False
            self._viewers.add(client_id)
            self._joined += 1
            self._names[client_id] = f"viewer {self._joined}"
            self.roster_version += 1
            return True

    def forget(self, client_id: int) -> None:
        with self._lock:
            self._viewers.discard(client_id)
            self._presenters.discard(client_id)
            self._key_tries.pop(client_id, None)
            self._names.pop(client_id, None)
            if self._student == client_id:  # a student who leaves loses the controls
                self._student = None
            self.roster_version += 1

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
            return client_id in self._presenters or client_id == self._student

    def is_presenter(self, client_id: int | None) -> bool:
        """Steers and may hand the controls on (a student let steer may not)."""
        if client_id is None:
            return False
        with self._lock:
            return self.everyone_steers or client_id in self._presenters

    # -- names and handing over -----------------------------------------------------------------------
    def name(self, client_id: int) -> str:
        with self._lock:
            return self._names.get(client_id, "")

    def rename(self, client_id: int, text: str) -> str:
        """Set a viewer's own name (check_viewer_name's ValueError when it is not one); the name."""
        name = check_viewer_name(text)
        with self._lock:
            if client_id in self._viewers and self._names.get(client_id) != name:
                self._names[client_id] = name
                self.roster_version += 1
        return name

    @property
    def student(self) -> int | None:
        """The viewer a presenter let steer, if any."""
        with self._lock:
            return self._student

    def roster(self) -> list[tuple[int, str, str]]:
        """(client id, name, role) of every viewer in the order they came; role "presenter",
        "steers" (the student) or "watches"."""
        with self._lock:

            def role(c: int) -> str:
                return "presenter" if c in self._presenters else "steers" if c == self._student else "watches"

            return [(c, self._names[c], role(c)) for c in sorted(self._viewers) if c in self._names]

    def let_steer(self, by: int, client_id: int) -> int | None:
        """A presenter lets one viewer steer (ValueError when `by` is no presenter or `client_id`
        no spectator); the viewer who had the controls before (they lose them), if any."""
        with self._lock:
            if by not in self._presenters:
                raise ValueError("only a presenter hands over the controls")
            if client_id not in self._viewers or client_id in self._presenters:
                raise ValueError("that viewer is not a spectator here")
            before, self._student = self._student, client_id
            self.roster_version += 1
            return before if before != client_id else None

    def take_back(self, by: int) -> int | None:
        """A presenter takes the controls back at once; the viewer who had them, if any."""
        with self._lock:
            if by not in self._presenters:
                raise ValueError("only a presenter takes the controls back")
            before, self._student = self._student, None
            self.roster_version += 1
            return before

    def promote(self, client_id: int, key: str) -> str:
        """Make a viewer a presenter if `key` is the presenter key (compared in constant time):
        "ok", "wrong", "wait" (too soon after this viewer's last try), "busy" (too many tries on the
        server) or "out" (KEY_TRIES failures: the caller disconnects the viewer)."""
        if self.everyone_steers:
            return "ok"
        now = time.monotonic()
        with self._lock:
            failures, last = self._key_tries.get(client_id, (0, -1e9))
            if now - last < KEY_GAP_S:
                return "wait"
            self._key_tries[client_id] = (failures, now)
            if not self._keys.allow():
                return "busy"
            if len(key) <= KEY_MAX and hmac.compare_digest(key.strip().encode(), self.presenter_key.encode()):
                self._presenters.add(client_id)
                self._key_tries.pop(client_id, None)
                if self._student == client_id:  # a presenter now: no one's to take back
                    self._student = None
                self.roster_version += 1
                return "ok"
            failures += 1
            self._key_tries[client_id] = (failures, now)
            return "out" if failures >= KEY_TRIES else "wrong"


class QueueWatch:
    """Drops a viewer whose send queue stays over the bound for the stated time (its own thread)."""

    def __init__(self, server, servers: list, access: Access) -> None:
        self.server, self.servers, self.access = server, servers, access
        self._over: dict[object, float] = {}  # connection -> when its queue went over the bound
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
                    if viser_private.queued_bytes(connection) <= self.access.queue_bound:
                        self._over.pop(connection, None)
                    elif now - self._over.setdefault(connection, now) >= self.access.queue_seconds:
                        self._over.pop(connection, None)
                        self.access.dropped_stalled += 1
                        viser_private.abort_connection(self.server, connection)
            for gone in [c for c in self._over if c not in live]:
                self._over.pop(gone, None)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
