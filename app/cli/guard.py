"""What the command line does against careless and hostile use (issue 24): SIGTERM taken as Ctrl+C,
terminal output with its control characters escaped, output paths checked before a run.
Installed by app.cli.main only (importing this changes nothing)."""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

from blindgrasp.control.errors import ConfigError
from blindgrasp.sim.study.pool import die_with_parent  # noqa: F401 (the command line's children too)


def _terminate(signum, frame) -> None:
    raise KeyboardInterrupt  # the Ctrl+C paths keep the data, mark it and end the children


@contextlib.contextmanager
def sigterm_as_ctrl_c() -> Iterator[None]:
    """SIGTERM (systemd, docker stop, Slurm, timeout) handled as Ctrl+C in the main thread. A handler,
    not the default action, is also what makes PID 1 (in a container) receive it at all."""
    old = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")  # keeps \t and \n


def escape_control(text: str) -> str:
    """Control characters (an ANSI escape in a scenario name or a path, a carriage return that would
    write over the line) shown as \\x1b, not obeyed."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


class EscapingStream:
    """A text stream that writes what it is given with the control characters escaped, but for the
    carriage return that starts a write: a progress bar's redraw (common.ProgressBar writes each
    state in one write, "\\r" first); a \\r inside a text (a path's) is escaped like the rest."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        if text.startswith("\r"):
            return self._stream.write("\r" + escape_control(text[1:]))
        return self._stream.write(escape_control(text))

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextlib.contextmanager
def escaped_terminal() -> Iterator[None]:
    old = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = EscapingStream(sys.stdout), EscapingStream(sys.stderr)
    try:
        yield
    finally:
        sys.stdout, sys.stderr = old


def folder_arg(text: str) -> str:
    """An argparse type for an output folder: a name, not the empty string (which is the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder name, got an empty one (write . for this folder)")
    return text


def file_arg(text: str) -> str:
    """An argparse type for an output file: a name that does not end in a separator."""
    if not text.strip() or text.endswith(("/", "\\")):
        raise argparse.ArgumentTypeError(f"expected a file name, got {text!r}")
    return text


class OutputClash(ConfigError):
    """An output file names a folder, a file the command writes itself, another output, or what is
    not a regular file (a device, a FIFO, a symlink, or a path through one)."""


def _through_symlink(flag: str, path: Path, error: type[ConfigError]) -> None:
    """`error` when a part of `path` as written is a symlink: an output is never written through one."""
    from blindgrasp.sim.output.atomic import symlink_on

    link = symlink_on(path)
    if link is not None:
        to = os.readlink(link)
        what = f"is a symlink (to {to})" if link == path else f"goes through a symlink ({link} -> {to})"
        raise error(f"{flag} {path}: {what}; outputs are not written through symlinks (give the real path)")


def check_output_file(flag: str, path: str | Path, out: Path, own) -> Path:
    """`path` may be written by the command: a regular file or none yet, not through a symlink, not a
    folder, not a file it writes in `out` (own(name) is true)."""
    from blindgrasp.sim.output.atomic import not_regular

    path = Path(path)
    try:
        _through_symlink(flag, path, OutputClash)
        if path.is_dir():
            raise OutputClash(f"{flag} {path}: is a folder; give a file name (such as {path / 'replay.html'})")
        kind = not_regular(path)
        if kind is not None:
            raise OutputClash(f"{flag} {path}: is {kind}; an output is written only as a regular file")
        clash = path.resolve().parent == Path(out).resolve() and own(path.name)
    except OSError as exc:
        raise OutputClash(f"{flag} {path}: cannot be used ({exc.strerror or exc})") from None
    if clash:
        raise OutputClash(f"{flag} {path}: the run writes {path.name} there itself; give another name")
    return path


def check_distinct(outputs) -> None:
    """OutputClash when two of the (flag, path) outputs given name one file (one would overwrite the other)."""
    seen: dict[str, str] = {}
    for flag, path in outputs:
        if not path:
            continue
        try:
            key = os.path.normcase(str(Path(path).resolve()))
        except (OSError, RuntimeError) as exc:
            raise OutputClash(f"{flag} {path}: cannot be used ({exc})") from None
        if key in seen:
            raise OutputClash(f"{flag} {path}: {seen[key]} names the same file; give each output its own name")
        seen[key] = flag


def check_out_files(flag: str, out: Path, own) -> None:
    """The files already in the folder `out` that the command writes (own(name) is true) are regular
    files: none of them is a device, a FIFO or a symlink (which a write would replace)."""
    from blindgrasp.sim.output.atomic import OutputError, not_regular

    try:
        names = sorted(e.name for e in os.scandir(out) if own(e.name))
        for name in names:
            kind = not_regular(Path(out) / name)
            if kind is not None:
                raise OutputError(f"{flag} {out}: {name} there is {kind}; an output is written only as a regular file")
    except OSError as exc:
        raise OutputError(f"{flag} {out}: cannot be looked at ({exc.strerror or exc})") from None


def check_out_folder(flag: str, path: str | Path, own) -> None:
    """What output_dir and check_out_files refuse, without making the folder (a sweep makes its own)."""
    from blindgrasp.sim.output.atomic import OutputError

    path = Path(path)
    try:
        _through_symlink(flag, path, OutputError)
        folder = path.is_dir()
    except OSError as exc:
        raise OutputError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None
    if folder:
        check_out_files(flag, path, own)


def output_dir(flag: str, path: str | Path) -> Path:
    """check_output_dir, with a folder that cannot even be looked at (/proc/1/cwd/...) refused as
    well, and one given through a symlink (its files would be written through it)."""
    from blindgrasp.sim.output.atomic import OutputError, check_output_dir

    try:
        _through_symlink(flag, Path(path), OutputError)
        return check_output_dir(Path(path))
    except OSError as exc:
        raise OutputError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None


def figure_file(name: str) -> bool:
    """A file name a figure of the headless commands may have (.png, .pdf, .svg)."""
    from blindgrasp.sim.output.figure_format import FIGURE_FORMATS

    return name.lower().endswith(tuple(f".{f}" for f in FIGURE_FORMATS))


def run_files(name: str) -> bool:
    """A file name `blindgrasp run` writes in its --out folder: the trajectory, the summary, the figures."""
    from blindgrasp.sim.output.files import CSV, NPZ, SUMMARY

    return name in (NPZ, CSV, SUMMARY) or figure_file(name)


def host_arg(text: str) -> str:
    """An argparse type for --host: an IP address, or a name this machine resolves (checked now, so that a
    bad address is not reported later as a port in use)."""
    import ipaddress
    import socket

    with contextlib.suppress(ValueError):
        ipaddress.ip_address(text)
        return text
    dotted_numbers = re.fullmatch(r"[0-9.]+", text)  # 999.1.1.1: meant as an address, and not one
    if dotted_numbers or len(text) > 253 or not re.fullmatch(r"[A-Za-z0-9.-]+", text):
        raise argparse.ArgumentTypeError(f"expected an IP address or a host name, got {text!r}")
    try:
        socket.getaddrinfo(text, None)
    except (OSError, UnicodeError) as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: not an address this machine resolves ({exc})") from None
    return text
