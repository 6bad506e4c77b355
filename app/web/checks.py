"""What a viewer or the command line gives the lecture hall, checked: presenter keys, viewer names,
allowed origins (the words of each refusal are the user's)."""

from __future__ import annotations

import ipaddress
import secrets
import socket
from urllib.parse import urlsplit

from blindgrasp.control.errors import ConfigError

KEY_MIN, KEY_MAX = 8, 64  # presenter key length [characters]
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


def names_this_machine(hostname: str) -> bool:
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
