"""The files of a run: trajectory.npz / trajectory.csv / summary.json and the figures, each
written whole or not at all (sim/output/atomic.py)."""

from __future__ import annotations

import io
import itertools
from pathlib import Path

import numpy as np

from blindgrasp.sim.output.atomic import check_output_dir, write_atomic, write_json
from blindgrasp.sim.recording import SNAPSHOT_COLUMNS

NPZ, CSV, SUMMARY = "trajectory.npz", "trajectory.csv", "summary.json"


def csv_columns(data: dict[str, np.ndarray], names) -> tuple[list[str], np.ndarray]:
    """Named arrays as flat CSV columns: q_0..q_12, R_00..R_22 (row, column), push_0..push_5,
    roll_000..roll_221 (finger, tangent). Arrays beyond the snapshot's take their own shape."""
    header, cols = [], []
    n = len(data["t"])
    for key in names:
        shape = SNAPSHOT_COLUMNS[key] if key in SNAPSHOT_COLUMNS else np.shape(data[key])[1:]
        if not shape:
            header.append(key)
        else:
            header += [f"{key}_" + "".join(map(str, i)) for i in itertools.product(*map(range, shape))]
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
    from blindgrasp.sim.run import EXPLAINED, trajectory_names

    out = check_output_dir(out)
    names = trajectory_names(result.data)
    written = write_trajectory(out, result.data, names)
    written.append(write_json(out / SUMMARY, result.summary))
    if figures and result.data["t"].size > 1:
        from blindgrasp.sim.output.figures import write_figures

        written += write_figures(
            result.data, out, result.scenario.gains.f_d, title=f"{result.scenario.name} ({result.backend})", fmt=fmt
        )
        if all(k in result.data for k in EXPLAINED):
            from blindgrasp.sim.output.explain_figure import write_explained

            written.append(
                write_explained(result.data, out, title=f"{result.scenario.name} ({result.backend})", fmt=fmt)
            )
    return written
