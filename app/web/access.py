"""Who may steer, how many may watch, how fast any one viewer may talk, and who may connect.

On loopback (the default) everyone steers. On any other address only presenters steer: a viewer
becomes one by entering the presenter key the server printed at start; everyone else is a
spectator, who sees everything live but whose drags, clicks and edits change nothing. `--open`
lets everyone steer there too. `--rehearse` applies the lecture hall's rules on loopback as well
(a teacher tries the spectators' view with a second browser window on this machine). Every
viewer's messages are rate-limited, and a viewer that keeps flooding is disconnected, so that no
one viewer can slow the simulation or the others.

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
"viewer N" until they set one; no two alike) by which the presenter finds them, and picks them by
their id (a viewer who renames itself after another is not the one picked).
"""

from __future__ import annotations

import hmac
import threading
import time
import unicodedata
from urllib.parse import urlsplit

from blindgrasp.app.web.checks import (
    KEY_MAX,
    check_presenter_key,
    check_viewer_name,
    names_this_machine,
    new_presenter_key,
    parse_origin,
)
from blindgrasp.app.web.defaults import LOCAL_HOSTS, MAX_VIEWERS_DEFAULT
from blindgrasp.app.web.traffic import (
    CONNECT_BURST,
    CONNECT_RATE,
    Budget,
    install_flood_guard,
)

KEY_GAP_S = 1.0  # between one viewer's attempts
KEY_RATE, KEY_BURST = 1.0, 5.0  # attempts a second server-wide (and in one burst)
KEY_TRIES = 3  # failed attempts: disconnected


def _name_key(name: str) -> str:
    """A name as two names that read alike compare: NFKC (full-width and compatibility forms), any case."""
    return unicodedata.normalize("NFKC", name).casefold()


class Access:
    """Roles, the viewer cap, origins, new connections and presenter key attempts (thread-safe: the
    event loop, the panels' callbacks and the drawing read it; `_lock` guards the roster)."""

    def __init__(
        self,
        host: str,
        presenter_key: str | None = None,
        open_access: bool = False,
        max_viewers: int = MAX_VIEWERS_DEFAULT,
        allow_origins: tuple[str, ...] = (),
        rehearse: bool = False,
    ) -> None:
        self.rehearsing = rehearse and not open_access
        self.everyone_steers = (host in LOCAL_HOSTS and not self.rehearsing) or open_access
        if presenter_key is not None:
            check_presenter_key(presenter_key)
        self.presenter_key = None if self.everyone_steers else (presenter_key or new_presenter_key())
        self.max_viewers = max_viewers
        self.allow_origins = frozenset(parse_origin(o) for o in allow_origins)
        # Written on viser's event loop alone (the handshake), read anywhere: one writer, no lock.
        self.refused_origins = 0
        self.refused_connections = 0  # over the connection rate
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
        self.clock = time.monotonic  # the key attempts' clock (a test moves its own)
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
        return bool(name) and names_this_machine(name) and origin in (f"http://{host}", f"https://{host}")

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
            while self._taken(f"viewer {self._joined}", client_id):  # a name someone gave themselves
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
        """Set a viewer's own name; the name. ValueError when it is not one (check_viewer_name) or when
        another viewer has it (in any case or Unicode spelling): names are unique on the roster, though
        the hand-off picks a viewer by its id, never by its name."""
        name = check_viewer_name(text)
        with self._lock:
            if client_id in self._viewers and self._names.get(client_id) != name:
                if self._taken(name, client_id):
                    raise ValueError(f"another viewer is called {name!r}; choose another name")
                self._names[client_id] = name
                self.roster_version += 1
        return name

    def _taken(self, name: str, client_id: int) -> bool:
        """Another viewer's name is `name`, compared as a person reads them (case, Unicode forms);
        called with _lock held."""
        key = _name_key(name)
        return any(_name_key(n) == key for c, n in self._names.items() if c != client_id)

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
        now = self.clock()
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
