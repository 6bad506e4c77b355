"""Headless runs: a scenario's timeline on a backend, recorded, summarised and written to files.

Files written by `blindgrasp run` (names and keys are read by other tools; keep them):
trajectory.npz / trajectory.csv, summary.json, and the figures of sim/output/figures.py.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.backends.checks import SETTLE_S, DropMonitor, SimulationDiverged, StopReason, TipThrough
from blindgrasp.sim.backends.snapshot import ROW, ROW_WIDTH
from blindgrasp.sim.explain import roll, summary_values
from blindgrasp.sim.forces import FORCE_KEYS, force_summary
from blindgrasp.sim.mismatch import mismatch_angle_deg, mismatch_position
from blindgrasp.sim.recording import Recording, snapshot_columns
from blindgrasp.sim.scenario import Scenario, Timeline

# The npz arrays `blindgrasp run` writes (the contract), each a Snapshot attribute of that name.
TRAJECTORY = ("t", "q", "qd", "x", "R", "x_m", "r_virtual", "x_d", "r_d", "f", "dr", "u", "push")
# Also recorded, for the figures and the summary (not part of the npz contract).
EXTRA = ("v", "omega", "slip", "energy", "multipliers", "x0")
# The forces observer (control/force_observer.py, stepped by the backend with the blind observer):
# each tip's estimated contact force in the face's axes beside the true one, the cone use, the slip
# flags and the reflex's squeeze factor; in the npz and the CSV too (sim/forces.py judges them).
FELT = ("f_est", "f_true", "cone_use", "slip_flag", "squeeze")
RECORDED = TRAJECTORY + EXTRA + ("constraint_residual",) + FELT
# The explanation and the observer, also in the npz and the CSV: the observer's pose (from q and
# q_dot only: control/observer.py, stepped by the backend each control step, in its samples),
# each contact's displacement over its face, the slip (sim/explain.py).
EXPLAINED = ("x_est", "R_est", "roll", "slip")
DRAWN = ("x0", "contact_point", "contact_normal", "in_contact")  # what a replay draws beyond RECORDED


def trajectory_names(available) -> tuple[str, ...]:
    """The arrays (and, flattened, the CSV's columns) a trajectory file holds: TRAJECTORY, then
    those of EXPLAINED and FELT that `available` (names, or a dict of arrays) has. `blindgrasp run` and the
    page's CSV / npz downloads both write exactly these."""
    return TRAJECTORY + tuple(k for k in EXPLAINED + FELT if k in available and k not in TRAJECTORY)


RECOVERED_M = 1e-3  # "recovered": back within 1 mm of x_d after the last disturbance
RECORD_DT = 1e-3  # s of simulated time between the samples of a headless run
# summary.json's keys, in its order (read by other tools, and the columns of a sweep's results.csv).
SUMMARY_KEYS = (
    "scenario",
    "backend",
    "sim_time_s",
    "wall_time_s",
    "real_time_factor",
    "steps",
    "final_position_error_m",
    "final_attitude_error",
    "min_grasp_force_N",
    "detached",
    "final_joint_speed_rad_s",
    "final_object_speed_m_s",
    "mismatch_position_m",
    "mismatch_angle_deg",
    "max_slip_m",
    "max_constraint_residual",
    "interrupted",
    "dropped",
    "stop_reason",
    "max_push_N",
    "recovered",
    "tip_through",
    "friction_needed",
    "stop",
    "observer_angle_error_deg",
    "observer_angle_error_max_deg",
    "observer_position_error_m",
    "object_angle_error_deg",
    "object_position_error_m",
    "slip_angle_share_deg",
    "roll_m",
    "slip_m",
    "share_deg",
    "steer",
    *FORCE_KEYS,
)


@dataclass
class RunResult:
    scenario: Scenario
    backend: str
    data: dict[str, np.ndarray]
    summary: dict
    error: str | None  # why the run stopped early (divergence), or None
    interrupted: bool = False  # stopped by the user (Ctrl+C): the data so far is kept
    dropped: str | None = None  # the object left the grasp (a physical event: the run stops there)
    tip_through: str | None = None  # a fingertip went through the object (the contact law's limit; stops it too)
    stop: StopReason = StopReason.FINISHED  # which of these ended it


def recovered(scenario: Scenario, data: dict, stopped: bool) -> bool | None:
    """After the last disturbance ended, did the virtual position come back within RECOVERED_M of
    x_d (at the end) with every finger in contact all along? None without disturbances."""
    if not scenario.disturbances:
        return None
    t = data["t"]
    if stopped or not t.size:
        return False
    start = min(d.t for d in scenario.disturbances) + t[0]
    end = max(d.t + d.duration for d in scenario.disturbances) + t[0]
    if t[-1] <= end:
        return False  # the run ended before the push did: nothing to judge
    held = bool(np.all(data["f"][t >= start] > 0.0))
    return held and float(np.linalg.norm(data["x_m"][-1] - data["x_d"][-1])) <= RECOVERED_M


def summarize(
    scenario: Scenario,
    backend: str,
    data: dict,
    wall: float,
    steps: int,
    residual,
    stop: StopReason = StopReason.FINISHED,
    stop_reason: str | None = None,
    steer: str = "virtual",
) -> dict:
    """summary.json's values (SUMMARY_KEYS): stop is why the run ended, stop_reason its sentence
    (None when it went its whole course), steer what the set-points steered (control/steer.py)."""
    t = data["t"]
    last = -1
    after = t >= SETTLE_S
    f_after = data["f"][after] if np.any(after) else data["f"]
    r_v, r_d = data["r_virtual"][last], data["r_d"][last]
    sim_time = float(t[last] - t[0]) if t.size else 0.0
    summary = {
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
        "mismatch_position_m": mismatch_position(data["x"][last], data["x_m"][last]),
        "mismatch_angle_deg": mismatch_angle_deg(data["R"][last], data["R"][0], r_v, data["r_virtual"][0]),
        "max_slip_m": float(data["slip"][last].max()),
        "max_constraint_residual": residual,
        "interrupted": stop is StopReason.INTERRUPTED,
        "dropped": stop is StopReason.DROPPED,
        "stop_reason": stop_reason,  # None when the run went its whole duration
        "max_push_N": float(np.linalg.norm(data["push"][:, :3], axis=1).max()) if "push" in data and t.size else 0.0,
        "recovered": recovered(scenario, data, stop is not StopReason.FINISHED),
        "tip_through": stop is StopReason.TIP_THROUGH,
        "friction_needed": friction_needed(data),
        "stop": stop.value,
    }
    summary.update(dict.fromkeys(SUMMARY_KEYS[len(summary) :]))  # null without samples or the explanation
    if t.size and EXPLAINED[0] in data and "roll" in data:
        summary.update(summary_values(data, summary["mismatch_angle_deg"]))
    summary["steer"] = steer
    if t.size and FELT[0] in data:
        summary.update(force_summary(data))
    assert tuple(summary) == SUMMARY_KEYS, "summary.json's keys and SUMMARY_KEYS must agree"
    return summary


def friction_needed(data: dict) -> float | None:
    """The paper's model: the largest |lambda_j| / f_j after the settling, the friction coefficient
    its rolling constraints take for granted (they hold any tangential load; MuJoCo's pairs have
    mu = 1.5 and slip beyond it). None for MuJoCo (no multipliers) or with no finger pressing."""
    lam = data.get("multipliers")
    if lam is None or not np.isfinite(lam).any():
        return None
    after = data["t"] >= SETTLE_S
    tangential = np.linalg.norm(lam[after].reshape(-1, 3, 2), axis=2)
    f = data["f"][after]
    pressing = f > 0.0
    return float((tangential[pressing] / f[pressing]).max()) if pressing.any() else None


def run_scenario(
    scenario: Scenario,
    backend: Backend,
    duration: float | None = None,
    record_dt: float = RECORD_DT,
    progress: Callable[[float], None] | None = None,
    columns=RECORDED,
) -> RunResult:
    """Run the scenario's timeline from its initial posture, recording every record_dt of
    simulated time. A divergence stops the run, and Ctrl+C (or SIGTERM, which the CLI takes as
    Ctrl+C) interrupts it, and the object dropped ends it: each time what was recorded up to then
    is returned, with the reason.

    The samples are made by the backend's compiled loop (Backend.record) in blocks between the
    timeline's events, and checked (the watchdog, the drop) a block at a time."""
    duration = scenario.duration if duration is None else duration
    backend.apply_scenario(scenario)
    timeline = Timeline(scenario, backend.grasp_frame, backend.dt, backend.steps)
    per_record = max(1, round(record_dt / backend.dt))
    n_records = int(math.floor(duration / (per_record * backend.dt) + 1e-9))
    explained = ("q", "qd", "x", "R", "x0", "x_est", "R_est")  # what the explanation reads
    columns = tuple(columns) + tuple(c for c in explained if c not in columns)
    recording = Recording(snapshot_columns(columns, np.float64), chunk=n_records + 1)
    error, interrupted, dropped, tip_through = None, False, None, None
    drops = DropMonitor()
    runs = recording.row_runs(ROW)
    start = time.perf_counter()
    steps0 = backend.steps

    def keep(rows: np.ndarray) -> bool:
        """Check and record a block of rows; False when the run ends in it (whichever comes first:
        a divergence, or the object dropped, which ends the run there)."""
        nonlocal error, dropped
        good, diverged = backend.watchdog.check_rows(rows)
        at, dropped = drops.update_rows(rows[:good])
        if dropped is None:
            error = diverged
        recording.add_rows(rows[: min(good, at + 1)], runs)
        return error is None and dropped is None

    try:
        timeline.apply(backend)  # the set-points due at the start
        going = keep(backend.sample_row()[None])
        done = 0
        while going and done < n_records:
            to_event = timeline.steps_to_next_event(backend.steps)
            try:
                if to_event is not None and to_event <= per_record:  # the event is in the next interval:
                    backend.step(to_event)  # step to it, apply it (a set-point holds from its time on),
                    timeline.apply(backend)  # then finish the interval and sample
                    left = per_record - to_event
                    rows = backend.record(1, left) if left else backend.sample_row()[None]
                else:  # the samples before the next event's interval, in one compiled call
                    n = n_records - done if to_event is None else (to_event - 1) // per_record
                    rows = backend.record(min(n, n_records - done, BLOCK), per_record)
            except SimulationDiverged as exc:
                keep(getattr(exc, "rows", np.empty((0, ROW_WIDTH))))
                if isinstance(exc, TipThrough) and error is None and dropped is None:
                    tip_through = str(exc)  # a physical event, not a numerical failure
                else:
                    error = error or str(exc)
                break
            going = keep(rows)
            done += len(rows)
            if progress is not None:
                progress(done / max(n_records, 1))
    except KeyboardInterrupt:
        interrupted = True
    wall = time.perf_counter() - start
    data = recording.data()
    if data["t"].size:
        data["roll"] = roll(data)
    residual = data.get("constraint_residual")
    residual = float(np.nanmax(residual)) if residual is not None and np.isfinite(residual).any() else None
    if error:
        stop, reason = StopReason.DIVERGED, f"diverged: {error}"
    elif interrupted:
        stop, reason = StopReason.INTERRUPTED, "interrupted (Ctrl+C or SIGTERM)"
    elif dropped:
        stop, reason = StopReason.DROPPED, dropped
    elif tip_through:
        stop, reason = StopReason.TIP_THROUGH, tip_through
    else:
        stop, reason = StopReason.FINISHED, None
    summary = summarize(
        scenario, backend.name, data, wall, backend.steps - steps0, residual, stop, reason, backend.steer
    )
    return RunResult(scenario, backend.name, data, summary, error, interrupted, dropped, tip_through, stop)


BLOCK = 250  # samples per compiled call (a quarter of a simulated second): progress and Ctrl+C in between
