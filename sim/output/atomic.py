"""Files written whole or not at all: to a temporary name in the same folder, then renamed into
place (a rename within one file system is atomic), so an interrupted write leaves no partial
file under a final name. An output folder is checked before anything is simulated."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from blindgrasp.control.errors import ConfigError


@functools.cache
def _umask() -> int:
    """The process umask, which a file written here honours as open() would (mkstemp makes 0600).
    Linux says it in /proc; elsewhere os.umask can only read it by setting it (and back)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


class OutputError(ConfigError):
    """The output folder cannot be used (a file, not writable, ...)."""


KINDS = (
    (stat.S_ISLNK, "a symlink"),
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISCHR, "a device"),
    (stat.S_ISBLK, "a device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


def not_regular(path: Path) -> str | None:
    """What `path` itself is (a symlink is not followed) when it exists and is not a regular file:
    "a symlink", "a folder", "a device", ...; None when it is a regular file or does not exist.
    An OSError other than a missing file (a name too long, no permission) is raised."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    if stat.S_ISREG(mode):
        return None
    return next((kind for test, kind in KINDS if test(mode)), "not a regular file")


def symlink_on(path: Path) -> Path | None:
    """The first part of `path` as written (a folder on the way, or the file itself) that is a
    symlink, if any: an output is never written through one."""
    path = Path(path)
    parts = path.parts
    for k in range(1, len(parts) + 1):
        prefix = Path(*parts[:k])
        if os.path.islink(prefix):
            return prefix
    return None


def refuse_special(path: Path) -> None:
    """OutputError when `path` exists and is not a regular file: an output never replaces a
    device, a FIFO, a socket or a symlink (nor writes through the symlink to its target)."""
    try:
        kind = not_regular(path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    if kind is not None:
        raise OutputError(f"{path}: is {kind}; an output is written only as a regular file (it was left as it is)")


def check_output_dir(out: Path) -> Path:
    """Create `out` if needed and prove it writable now, before a long simulation."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".blindgrasp-probe-"):
            pass
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    return out


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside `path`; renamed to `path` when the block completes, removed if not.
    `path` may be a regular file (replaced) or absent; anything else is an OutputError, checked
    before the write and again just before the rename (something made there meanwhile is kept)."""
    path = Path(path)
    refuse_special(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix + ".part")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600
        refuse_special(path)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def write_atomic(path: Path, write: Callable[[Path], None]) -> Path:
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def write_json(path: Path, obj) -> Path:
    return write_atomic(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=2) + "\n"))
