"""`blindgrasp compare`: one scenario on both backends, their differences, the figures overlaid."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from blindgrasp.control.rotations import rotation_angle_deg
from blindgrasp.sim.output.atomic import check_output_dir, write_json
from blindgrasp.sim.output.figures import write_figures
from blindgrasp.sim.run import RunResult, run_scenario
from blindgrasp.sim.scenario import Scenario

COMPARED = {
    "x_m": "virtual position x_M [m]",
    "x": "true object position x [m]",
    "r_virtual": "virtual frame R~, all nine elements",
    "f": "normal forces f_j [N]",
}


def differences(a: dict, b: dict) -> dict:
    """RMS and largest difference of each compared quantity, on the samples both runs have."""
    n = min(len(a["t"]), len(b["t"]))
    if n and not np.allclose(a["t"][:n], b["t"][:n], atol=1e-9):
        raise ValueError("the two runs were not recorded at the same times")
    out = {}
    for key, what in COMPARED.items():
        d = (a[key][:n] - b[key][:n]).reshape(n, -1)
        out[key] = {
            "what": what,
            "rms": float(np.sqrt(np.mean(d**2))),
            "max": float(np.abs(d).max()),
            "rms_per_element": np.sqrt(np.mean(d**2, axis=0)).tolist(),
            "max_per_element": np.abs(d).max(axis=0).tolist(),
        }
    # The object's attitude: the angle between the two models' true R at each sample [deg].
    angle = rotation_angle_deg(a["R"][:n] @ np.swapaxes(b["R"][:n], -1, -2)) if n else np.zeros(0)
    angle = np.atleast_1d(angle)
    out["R_angle_deg"] = {
        "what": "true object attitude R: the angle between the two [deg]",
        "rms": float(np.sqrt(np.mean(angle**2))) if n else 0.0,
        "max": float(angle.max()) if n else 0.0,
        "final": float(angle[-1]) if n else 0.0,
    }
    return out


def compare(
    scenario: Scenario, backends: dict, out: Path, duration: float | None = None, progress=None, fmt=None
) -> tuple[dict, dict[str, RunResult]]:
    """Both runs, compare.json and the figures overlaid. Ctrl+C (or SIGTERM) in a run stops there: the
    other is not started, and what ran is written, marked "interrupted": true."""
    out = check_output_dir(out)
    results = {}
    for name, backend in backends.items():
        results[name] = run_scenario(
            scenario, backend, duration=duration, progress=(lambda f, n=name: progress(n, f)) if progress else None
        )
        if results[name].interrupted:
            break
    interrupted = any(r.interrupted for r in results.values())
    report = {
        "scenario": scenario.name,
        "backends": list(backends),
        "difference": differences(*(r.data for r in results.values())) if len(results) == 2 else {},
        "summaries": {name: r.summary for name, r in results.items()},
        "errors": {name: r.error for name, r in results.items() if r.error},
        "interrupted": interrupted,
    }
    write_json(out / "compare.json", report)
    drawn = {name: r.data for name, r in results.items() if r.data["t"].size > 1}
    if drawn:
        write_figures(drawn, out, scenario.gains.f_d, title=f"{scenario.name}: {' vs '.join(backends)}", fmt=fmt)
    return report, results
