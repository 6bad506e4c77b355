"""The files of a run: trajectory.npz / trajectory.csv / summary.json and the figures.

Every file is written whole or not at all: to a temporary name in the same folder, then
renamed into place (a rename within one file system is atomic), so an interrupted write leaves
no partial file under a final name. The output folder is checked before anything is simulated.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from control.errors import ConfigError
from sim.recording import SNAPSHOT_COLUMNS

NPZ, CSV, SUMMARY = "trajectory.npz", "trajectory.csv", "summary.json"
_UMASK = os.umask(0)
os.umask(_UMASK)  # read once: files get the permissions open() would give them


class OutputError(ConfigError):
    """The output folder cannot be used (a file, not writable, ...)."""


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
    """A temporary path beside `path`; renamed to `path` when the block completes, removed if not."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix + ".part")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def write_atomic(path: Path, write: Callable[[Path], None]) -> Path:
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def csv_columns(data: dict[str, np.ndarray], names) -> tuple[list[str], np.ndarray]:
    """Named arrays as flat CSV columns: q_0..q_12, R_00..R_22 (row, column), push_0..push_5."""
    header, cols = [], []
    n = len(data["t"])
    for key in names:
        shape = SNAPSHOT_COLUMNS[key]
        if not shape:
            header.append(key)
        elif len(shape) == 1:
            header += [f"{key}_{i}" for i in range(shape[0])]
        else:
            header += [f"{key}_{i}{j}" for i in range(shape[0]) for j in range(shape[1])]
        cols.append(np.asarray(data[key]).reshape(n, -1))
    return header, np.hstack(cols) if cols else np.empty((n, 0))


def write_csv(stream, data: dict[str, np.ndarray], names) -> None:
    """The CSV table (header, then one row per sample) to a text stream."""
    header, table = csv_columns(data, names)
    stream.write(",".join(header) + "\n")
    np.savetxt(stream, table, delimiter=",", fmt="%.9g")


def csv_bytes(data: dict[str, np.ndarray], names) -> bytes:
    buf = io.StringIO()
    write_csv(buf, data, names)
    return buf.getvalue().encode()


def write_trajectory(out: Path, data: dict[str, np.ndarray], names) -> list[Path]:
    """trajectory.npz and trajectory.csv with the named arrays, each written atomically."""
    arrays = {k: data[k] for k in names}

    def npz(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    def csv(tmp: Path) -> None:
        with open(tmp, "w") as f:
            write_csv(f, arrays, names)

    return [write_atomic(out / NPZ, npz), write_atomic(out / CSV, csv)]


def write_json(path: Path, obj) -> Path:
    return write_atomic(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=2) + "\n"))


def write_outputs(result, out: Path, figures: bool = True) -> list[Path]:
    """Everything `blindgrasp run` writes for a RunResult (sim.run), each file atomically."""
    from sim.run import TRAJECTORY

    out = check_output_dir(out)
    written = write_trajectory(out, result.data, TRAJECTORY)
    written.append(write_json(out / SUMMARY, result.summary))
    if figures and result.data["t"].size > 1:
        from sim.figures import write_figures

        written += write_figures(result.data, out, result.scenario.gains.f_d,
                                 title=f"{result.scenario.name} ({result.backend})")  # fmt: skip
    return written
