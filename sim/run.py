"""Headless runs: a scenario's timeline on a backend, the recorder, the summary and the files.

Files written by `blindgrasp run` (names and keys are read by other tools; keep them):
trajectory.npz / trajectory.csv, summary.json, and the figures of sim/figures.py.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.backend import Backend, SimulationDiverged, Snapshot
from sim.scenario import Scenario

# npz arrays: name -> the Snapshot attribute it comes from and its per-sample shape.
TRAJECTORY = {
    "t": ("t", ()), "q": ("q", (13,)), "qd": ("qd", (13,)), "x": ("x", (3,)), "R": ("R", (3, 3)),
    "x_m": ("x_m", (3,)), "r_virtual": ("r_virtual", (3, 3)), "x_d": ("x_d", (3,)), "r_d": ("r_d", (3, 3)),
    "f": ("f", (3,)), "dr": ("dr", (3,)), "u": ("u", (13,)),
}  # fmt: skip
# Extra arrays kept for the figures and the summary (not part of the npz contract).
EXTRA = {"v": ("v", (3,)), "omega": ("omega", (3,)), "slip": ("slip", (3,)), "energy": ("energy", ())}
RECORDED = {**TRAJECTORY, **EXTRA}
SETTLE_S = 0.05  # the grasp settles within the first 50 ms: forces are judged after it


class Recorder:
    """Preallocated arrays, one row per recorded snapshot."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.n = 0
        self.arrays = {k: np.zeros((capacity, *shape)) for k, (_, shape) in RECORDED.items()}
        self._columns = [(self.arrays[k], attr) for k, (attr, _) in RECORDED.items()]
        self.residual_max: float | None = None

    def append(self, snap: Snapshot) -> None:
        if self.n == self.capacity:
            raise OverflowError("recorder full")
        for array, attr in self._columns:
            array[self.n] = getattr(snap, attr)
        if snap.constraint_residual is not None:
            self.residual_max = max(self.residual_max or 0.0, snap.constraint_residual)
        self.n += 1

    def data(self) -> dict[str, np.ndarray]:
        return {k: v[: self.n] for k, v in self.arrays.items()}


@dataclass
class RunResult:
    scenario: Scenario
    backend: str
    data: dict[str, np.ndarray]
    summary: dict
    error: str | None  # why the run stopped early, or None


def rotation_angle_deg(r: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def summarize(scenario: Scenario, backend: str, data: dict, wall: float, steps: int, residual) -> dict:
    t = data["t"]
    last = -1
    after = t >= SETTLE_S
    f_after = data["f"][after] if np.any(after) else data["f"]
    r_v, r_d = data["r_virtual"][last], data["r_d"][last]
    true_turn = data["R"][last] @ data["R"][0].T
    virtual_turn = r_v @ data["r_virtual"][0].T
    sim_time = float(t[last] - t[0]) if t.size else 0.0
    return {
        "scenario": scenario.name,
        "backend": backend,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "steps": int(steps),
        "final_position_error_m": float(np.linalg.norm(data["x_m"][last] - data["x_d"][last])),
        "final_attitude_error": float(np.linalg.norm(r_v[:, 0] - r_d[:, 0]) + np.linalg.norm(r_v[:, 1] - r_d[:, 1])),
        "min_grasp_force_N": float(f_after.min()),
        "detached": bool(np.any(f_after <= 0.0)),
        "final_joint_speed_rad_s": float(np.abs(data["qd"][last]).max()),
        "final_object_speed_m_s": float(np.linalg.norm(data["v"][last])),
        "mismatch_position_m": float(np.linalg.norm(data["x"][last] - data["x_m"][last])),
        "mismatch_angle_deg": rotation_angle_deg(true_turn @ virtual_turn.T),
        "max_slip_m": float(data["slip"][last].max()),
        "max_constraint_residual": residual,
    }


def run_scenario(
    scenario: Scenario,
    backend: Backend,
    duration: float | None = None,
    record_dt: float = 1e-3,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    """Run the scenario's set-point timeline, recording every record_dt of simulated time.

    A divergence stops the run; what was recorded up to it is returned with the reason.
    """
    duration = scenario.duration if duration is None else duration
    backend.set_gains(scenario.gains)
    backend.set_gravity(scenario.gravity)
    backend.reset(scenario.keyframe)
    x_m0, r_virtual0 = backend.grasp_frame
    steps_per_record = max(1, round(record_dt / backend.dt))
    n_records = int(math.floor(duration / (steps_per_record * backend.dt) + 1e-9))
    recorder = Recorder(n_records + 1)
    active = None
    error = None
    start = time.perf_counter()
    steps0 = getattr(backend, "steps", 0)
    try:
        for k in range(n_records + 1):
            setpoint = scenario.setpoint_at(backend.time)
            if setpoint is not active and setpoint is not None:
                backend.set_targets(setpoint.targets(x_m0, r_virtual0))
                active = setpoint
            recorder.append(backend.checked_snapshot())
            if progress is not None:
                progress(backend.time / duration)
            if k < n_records:
                backend.step(steps_per_record)
    except SimulationDiverged as exc:
        error = str(exc)
    wall = time.perf_counter() - start
    data = recorder.data()
    steps = getattr(backend, "steps", 0) - steps0
    summary = summarize(scenario, backend.name, data, wall, steps, recorder.residual_max)
    return RunResult(scenario, backend.name, data, summary, error)


def csv_columns(data: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray]:
    """The npz arrays as flat CSV columns: q_0..q_12, R_00..R_22 (row, column), and so on."""
    names, cols = [], []
    for key in TRAJECTORY:
        arr = data[key].reshape(len(data["t"]), -1)
        shape = TRAJECTORY[key][1]
        if not shape:
            names.append(key)
        elif len(shape) == 1:
            names += [f"{key}_{i}" for i in range(shape[0])]
        else:
            names += [f"{key}_{i}{j}" for i in range(shape[0]) for j in range(shape[1])]
        cols.append(arr)
    return names, np.hstack(cols)


def write_outputs(result: RunResult, out: Path, figures: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    traj = {k: result.data[k] for k in TRAJECTORY}
    np.savez(out / "trajectory.npz", **traj)
    names, table = csv_columns(result.data)
    np.savetxt(out / "trajectory.csv", table, delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    summary = dict(result.summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    written = [out / "trajectory.npz", out / "trajectory.csv", out / "summary.json"]
    if figures and result.data["t"].size > 1:
        from sim.figures import write_figures

        written += write_figures(result.data, out, result.scenario.gains.f_d, title=f"{result.scenario.name} "
                                 f"({result.backend})")  # fmt: skip
    return written
