"""The forces observer judged against the truth: force errors, slip events, their detection, false alarms.

What summary.json says of a run's estimated contact forces (control/force_observer.py: f_est, in
the estimated face's axes) against the true ones (f_true: MuJoCo's contact forces, the paper
model's f_j and multipliers, in the true face's axes), after the first ERROR_FROM_S of the run:

- force_error_normal_rel: each finger's RMS normal-force error over its mean true normal force,
  the worst finger's; force_error_normal_rms_N and force_error_tangential_rms_N: the worst
  finger's RMS error of the normal force and of the tangential force (the face's 2-vector);
- slip_events: the true slips, a finger's tangential slip faster than SLIP_SPEED for at least
  SLIP_MIN_S (the speed from the recorded slip distance, MuJoCo's own integral);
- slip_detected: every event flagged (its finger's flag up at some sample from ALARM_S before the
  event to its end); null when there was none;
- slip_detection_delay_s: the worst event's delay, from its start to its finger's first flag in
  that window (negative: flagged before the slip began); null without a detected event;
- false_slip_alarms: the flags (a finger's run of flagged samples) with no slip of that finger
  faster than SLIP_SPEED within ALARM_S of them.
"""

from __future__ import annotations

import numpy as np

from blindgrasp.sim.explain import ERROR_FROM_S

SLIP_SPEED = 1e-3  # m/s: a slip event is faster than this ...
SLIP_MIN_S = 0.005  # s: ... for at least this long
ALARM_S = 0.02  # s: a flag this close to a slip is not a false alarm (and may come this early)
FORCE_KEYS = (
    "force_error_normal_rel",
    "force_error_normal_rms_N",
    "force_error_tangential_rms_N",
    "slip_events",
    "slip_detected",
    "slip_detection_delay_s",
    "false_slip_alarms",
)


def slip_speed(t: np.ndarray, slip: np.ndarray) -> np.ndarray:
    """(n, 3) each contact's tangential slip speed [m/s] over the interval before each sample (0 at the first)."""
    speed = np.zeros_like(slip, dtype=float)
    if len(t) > 1:
        speed[1:] = np.diff(slip, axis=0) / np.diff(t)[:, None]
    return speed


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The maximal runs of True in a 1-d mask, as (first, last) indices."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def slip_events(t: np.ndarray, speed: np.ndarray) -> list[tuple[int, float, float]]:
    """(finger, start [s], end [s]) of each slip faster than SLIP_SPEED for at least SLIP_MIN_S. A
    sample's speed is over the interval before it, so a run of samples i..k slid from t[i-1] to t[k]."""
    events = []
    for j in range(speed.shape[1]):
        for first, last in runs(speed[:, j] > SLIP_SPEED):
            start = t[first - 1] if first > 0 else t[first]
            if t[last] - start >= SLIP_MIN_S - 1e-9:
                events.append((j, float(start), float(t[last])))
    return sorted(events, key=lambda e: e[1])


def detections(t, flags, events) -> list[float | None]:
    """Each event's delay [s] to its finger's first flag from ALARM_S before it to its end (None: missed)."""
    delays = []
    for j, start, end in events:
        seen = np.flatnonzero((flags[:, j] > 0.5) & (t >= start - ALARM_S - 1e-9) & (t <= end + 1e-9))
        delays.append(float(t[seen[0]] - start) if seen.size else None)
    return delays


def false_alarms(t, flags, speed) -> int:
    """The flags (runs of flagged samples, per finger) with no slip faster than SLIP_SPEED within ALARM_S."""
    count = 0
    for j in range(flags.shape[1]):
        slipping = t[speed[:, j] > SLIP_SPEED]
        for first, last in runs(flags[:, j] > 0.5):
            near = (slipping >= t[first] - ALARM_S - 1e-9) & (slipping <= t[last] + ALARM_S + 1e-9)
            count += not near.any()
    return count


def force_errors(f_est: np.ndarray, f_true: np.ndarray) -> tuple[float | None, float | None, float | None]:
    """(worst relative normal RMS error, worst normal RMS [N], worst tangential RMS [N]) over the
    fingers; f_est, f_true (n, 3, 3) in the faces' axes. None where nothing was estimated."""
    rel, normal, tangential = [], [], []
    for j in range(3):
        ok = np.isfinite(f_est[:, j]).all(axis=1)
        if not ok.any():
            continue
        e = f_est[ok, j] - f_true[ok, j]
        normal.append(float(np.sqrt(np.mean(e[:, 0] ** 2))))
        tangential.append(float(np.sqrt(np.mean(np.sum(e[:, 1:] ** 2, axis=1)))))
        mean = float(np.mean(f_true[ok, j, 0]))
        rel.append(normal[-1] / mean if mean > 0.0 else np.inf)
    if not normal:
        return None, None, None
    return float(max(rel)), max(normal), max(tangential)


def force_summary(data: dict) -> dict:
    """summary.json's FORCE_KEYS from a run's recorded t, slip, f_est, f_true and slip_flag (all
    None when the forces observer was off)."""
    t = data["t"]
    late = t - t[0] >= ERROR_FROM_S - 1e-9
    if not late.any() or not np.isfinite(data["f_est"][late]).any():
        return dict.fromkeys(FORCE_KEYS)
    t, flags = t[late], data["slip_flag"][late]
    speed = slip_speed(t, data["slip"][late])
    events = slip_events(t, speed)
    delays = detections(t, flags, events)
    found = [d for d in delays if d is not None]
    rel, normal, tangential = force_errors(data["f_est"][late], data["f_true"][late])
    return {
        "force_error_normal_rel": rel,
        "force_error_normal_rms_N": normal,
        "force_error_tangential_rms_N": tangential,
        "slip_events": len(events),
        "slip_detected": all(d is not None for d in delays) if events else None,
        "slip_detection_delay_s": max(found) if found else None,
        "false_slip_alarms": false_alarms(t, flags, speed),
    }
