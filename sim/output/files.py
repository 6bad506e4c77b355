"""The files of a run: trajectory.npz / trajectory.csv / summary.json and the figures, each
written whole or not at all (sim/output/atomic.py)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from blindgrasp.sim.output.atomic import check_output_dir, write_atomic, write_json
from blindgrasp.sim.recording import SNAPSHOT_COLUMNS

NPZ, CSV, SUMMARY = "trajectory.npz", "trajectory.csv", "summary.json"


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


def write_outputs(result, out: Path, figures: bool = True, fmt=None) -> list[Path]:
    """Everything `blindgrasp run` writes for a RunResult (sim.run), each file atomically; the
    figures as fmt (a FigureFormat; default PNG) says."""
    from blindgrasp.sim.run import TRAJECTORY

    out = check_output_dir(out)
    written = write_trajectory(out, result.data, TRAJECTORY)
    written.append(write_json(out / SUMMARY, result.summary))
    if figures and result.data["t"].size > 1:
        from blindgrasp.sim.output.figures import write_figures

        written += write_figures(result.data, out, result.scenario.gains.f_d,
                                 title=f"{result.scenario.name} ({result.backend})", fmt=fmt)  # fmt: skip
    return written
