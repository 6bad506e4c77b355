"""`blindgrasp bench`: costs measured side by side in one run, reported as ratios.

Each figure is the median over several rounds of a timed loop, so that the ratios compare
numbers taken under the same machine load.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import mujoco
import numpy as np

from control import BlindController, Gains, Targets
from control.paths import HAND_XML


def per_call_us(fun: Callable[[], object], calls: int, rounds: int = 7) -> float:
    """Median over rounds of the mean wall time of one call, in microseconds."""
    fun()
    samples = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(calls):
            fun()
        samples.append((time.perf_counter() - start) / calls * 1e6)
    return statistics.median(samples)


def paper_state(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("paper").id)
    mujoco.mj_forward(model, data)
    return data


def bench_foundation(calls: int = 20000) -> dict[str, float]:
    """One raw mj_step at the `paper` keyframe against one evaluation of the whole controller."""
    model = mujoco.MjModel.from_xml_path(str(HAND_XML))
    data = paper_state(model)
    qpos0, qvel0 = data.qpos.copy(), data.qvel.copy()

    def restore():
        data.qpos[:] = qpos0
        data.qvel[:] = qvel0

    def step_from_keyframe():
        restore()
        mujoco.mj_step(model, data)

    restore_us = per_call_us(restore, calls)
    step_us = per_call_us(step_from_keyframe, calls) - restore_us

    controller = BlindController()
    q, qd = qpos0[:13].copy(), np.zeros(13)
    first = controller(q, qd, Gains(), Targets(np.zeros(3), np.eye(3)))
    gains, targets = Gains(), Targets(first.x_m + [0, 0.003, 0.003], first.r_virtual)
    controller_us = per_call_us(lambda: controller(q, qd, gains, targets), calls)
    return {
        "mj_step_us": step_us,
        "controller_us": controller_us,
        "controller_to_step_ratio": controller_us / step_us,
        "mj_contacts_at_keyframe": int(data.ncon),
    }


def bench_pipeline(sim_seconds: float, control_every: int = 1) -> dict[str, float]:
    """paper-steps through the full pipeline (physics + controller + logging) against raw
    mj_step with zero torques on the same model, for the same simulated time, in this run."""
    from sim.mujoco_backend import MujocoBackend
    from sim.run import run_scenario
    from sim.scenario import load_scenario

    backend = MujocoBackend(control_every=control_every)
    result = run_scenario(load_scenario("paper-steps"), backend, duration=sim_seconds)
    pipeline_wall = result.summary["wall_time_s"]
    model, data = backend.model, backend.data
    mujoco.mj_resetDataKeyframe(model, data, model.key("paper").id)
    data.ctrl[:] = 0.0
    steps = result.summary["steps"]
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    raw_wall = time.perf_counter() - start
    return {
        "mujoco_pipeline_rtf": result.summary["sim_time_s"] / pipeline_wall,
        "mujoco_pipeline_to_raw_ratio": pipeline_wall / raw_wall,
        "mujoco_raw_rtf": result.summary["sim_time_s"] / raw_wall,
        "summary": result.summary,
    }


def run_bench(quick: bool = False) -> dict[str, float]:
    calls = 2000 if quick else 20000
    results: dict[str, float] = {}
    results.update(bench_foundation(calls))
    sim_seconds = 1.0 if quick else 6.0
    full = bench_pipeline(sim_seconds)
    results.update({k: v for k, v in full.items() if k != "summary"})
    slow = bench_pipeline(sim_seconds, control_every=4)
    results["mujoco_pipeline_rtf_control_1khz"] = slow["mujoco_pipeline_rtf"]
    results["mujoco_pipeline_to_raw_ratio_control_1khz"] = slow["mujoco_pipeline_to_raw_ratio"]
    keys = ("final_position_error_m", "final_attitude_error", "min_grasp_force_N", "mismatch_angle_deg")
    results["control_1khz_summary_change"] = {
        k: abs(slow["summary"][k] - full["summary"][k]) / max(abs(full["summary"][k]), 1e-12) for k in keys
    }
    return results


def format_report(results: dict[str, float]) -> str:
    lines = [
        f"one raw mj_step at the paper keyframe : {results['mj_step_us']:8.2f} us"
        f"  ({results['mj_contacts_at_keyframe']} contacts)",
        f"one controller evaluation (u_s+u_x+u_r): {results['controller_us']:8.2f} us",
        f"controller / mj_step                  : {results['controller_to_step_ratio']:8.2f}  (target <= 1.0)",
        f"paper-steps pipeline real-time factor : {results['mujoco_pipeline_rtf']:8.2f}  (controller at 4 kHz)",
        f"pipeline / raw mj_step (zero torques) : {results['mujoco_pipeline_to_raw_ratio']:8.2f}",
        f"  with the controller at 1 kHz        : rtf {results['mujoco_pipeline_rtf_control_1khz']:.2f}, "
        f"ratio {results['mujoco_pipeline_to_raw_ratio_control_1khz']:.2f}",
        "  summary change at 1 kHz            : "
        + ", ".join(f"{k} {v:.1%}" for k, v in results["control_1khz_summary_change"].items()),
    ]
    return "\n".join(lines)
