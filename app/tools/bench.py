"""`blindgrasp bench`: costs measured side by side in one run, reported as ratios.

Each figure is the median over several rounds of a timed loop, so that the ratios compare
numbers taken under the same machine load.
"""

from __future__ import annotations

import contextlib
import functools
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
from numba import njit

from blindgrasp.control import BlindController, Gains, Targets
from blindgrasp.control.force_observer import force_step
from blindgrasp.control.gravity import T_GRAVITY
from blindgrasp.control.kinematics import NQ, joint_frames, tip_kinematics, tips_into, tips_of_frames
from blindgrasp.control.law import P_C
from blindgrasp.control.observer import NO_FORCES, NONE_SLIP, observer_step
from blindgrasp.control.paths import HAND_XML
from blindgrasp.sim.backends.mujoco_kernels import contact_law, control_at, sample_into


def per_call_us(funs: dict[str, Callable[[], object]], calls: int, rounds: int = 9) -> dict[str, float]:
    """Median over rounds of the mean wall time of one call [us], for each function.

    The rounds interleave the functions, so that a slow spell of the machine hits all alike."""
    samples: dict[str, list[float]] = {name: [] for name in funs}
    for fun in funs.values():
        fun()
    for _ in range(rounds):
        for name, fun in funs.items():
            start = time.perf_counter()
            for _ in range(calls):
                fun()
            samples[name].append((time.perf_counter() - start) / calls * 1e6)
    return {name: statistics.median(values) for name, values in samples.items()}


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

    controller = BlindController()
    q, qd = qpos0[:13].copy(), np.zeros(13)
    first = controller(q, qd, Gains(), Targets(np.zeros(3), np.eye(3)))
    gains, targets = Gains(), Targets(first.x_m + [0, 0.003, 0.003], first.r_virtual)
    cost = per_call_us(
        {"restore": restore, "step": step_from_keyframe, "controller": lambda: controller(q, qd, gains, targets)},
        calls,
    )
    step_us = cost["step"] - cost["restore"]
    controller_us = cost["controller"]
    return {
        "mj_step_us": step_us,
        "controller_us": controller_us,
        "controller_to_step_ratio": controller_us / step_us,
        "mj_contacts_at_keyframe": int(data.ncon),
    }


def bench_pipeline(sim_seconds: float, rounds: int = 3) -> dict:
    """paper-steps through the full pipeline (physics + controller + logging at 1 kHz) with the
    controller at 4 kHz (every step) and at 1 kHz, against raw mj_step with zero torques on the
    same model for the same number of steps; rounds interleaved, medians reported."""
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.run import run_scenario
    from blindgrasp.sim.scenario import load_scenario

    scenario = load_scenario("paper-steps")
    walls: dict[str, list[float]] = {"every_step": [], "1khz": [], "raw": []}
    summaries = {}
    steps = 0
    for every in (1, 4):  # the first call of a process loads the compiled kernels: not timed
        run_scenario(scenario, MujocoBackend(control_every=every), duration=0.05)
    for _ in range(rounds):
        for key, every in (("every_step", 1), ("1khz", 4)):
            backend = MujocoBackend(control_every=every)
            result = run_scenario(scenario, backend, duration=sim_seconds)
            walls[key].append(result.summary["wall_time_s"])
            summaries[key] = result.summary
            steps = result.summary["steps"]
        model, data = backend.model, backend.data
        mujoco.mj_resetDataKeyframe(model, data, model.key("paper").id)
        data.ctrl[:] = 0.0
        start = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        walls["raw"].append(time.perf_counter() - start)
    wall = {k: statistics.median(v) for k, v in walls.items()}
    sim_time = summaries["every_step"]["sim_time_s"]
    keys = (
        "final_position_error_m",
        "final_attitude_error",
        "min_grasp_force_N",
        "mismatch_position_m",
        "mismatch_angle_deg",
        "max_slip_m",
    )
    return {
        "mujoco_pipeline_rtf": sim_time / wall["every_step"],
        "mujoco_pipeline_to_raw_ratio": wall["every_step"] / wall["raw"],
        "mujoco_raw_rtf": sim_time / wall["raw"],
        "mujoco_pipeline_rtf_control_1khz": sim_time / wall["1khz"],
        "mujoco_pipeline_to_raw_ratio_control_1khz": wall["1khz"] / wall["raw"],
        "control_1khz_summary_change": {
            k: abs(summaries["1khz"][k] - summaries["every_step"][k]) / max(abs(summaries["every_step"][k]), 1e-12)
            for k in keys
        },
    }


@njit(cache=True)
def _contact_law_loop(n, mj, contacts, physics):
    for _ in range(n):
        contact_law(mj, contacts, physics)


# The controller's and the observers' timed loops run uncounted, as the step's loop does
# (sim/backends/mujoco_kernels.py): with numba's reference counts each piece costs more than its
# share of the pipeline's step.


@njit(cache=True, _nrt=False)
def _control_loop(n, mj, hand, law, out):
    """n control steps as the step's loop makes them: the tips at q, then (27) into ctrl."""
    for _ in range(n):
        tips_into(out.tips, mj.qpos[:NQ], hand)
        control_at(out.tips, mj.qvel[:NQ], mj.ctrl, hand, law, law.target, out, 1.0)


@njit(cache=True)
def _observer_loop(n, mj, hand, observer):
    """n observer steps at the present q, q_dot (the tips once: the kernels share them with the
    controller), each from the same observer state."""
    q, qd = mj.qpos[:NQ].copy(), mj.qvel[:NQ].copy()
    x0, jl, ja = tip_kinematics(
        q, hand.parent, hand.placement_rot, hand.placement_pos, hand.axis, hand.tip_joint, hand.tip_pos
    )
    start = observer.state.copy()
    _observer_steps(n, observer, x0, jl, ja, qd, start)
    observer.state[:] = start


@njit(cache=True, _nrt=False)
def _observer_steps(n, observer, x0, jl, ja, qd, start):
    state = observer.state
    for _ in range(n):
        for k in range(state.shape[0]):
            state[k] = start[k]
        observer_step(state, observer.work, x0, jl, ja, qd, observer.dt, observer.known, NONE_SLIP, NO_FORCES)


@njit(cache=True)
def _force_loop(n, mj, hand, law, observer):
    """n control steps of the forces observer at the present q, q_dot and torque (the joint frames and
    tips once: the kernels share them with the controller and the blind observer), one after the
    other (it runs its pass every Feel.every of them: the mean over them is its cost per control step)."""
    q, qd = mj.qpos[:NQ].copy(), mj.qvel[:NQ].copy()
    rot, pos = joint_frames(q, hand.parent, hand.placement_rot, hand.placement_pos, hand.axis)
    x0, jl, ja = tips_of_frames(rot, pos, hand.parent, hand.axis, hand.tip_joint, hand.tip_pos)
    start = observer.felt.state.copy()
    _force_steps(n, mj, hand, law, observer, rot, pos, x0, jl, ja, qd)
    observer.felt.state[:] = start


@njit(cache=True, _nrt=False)
def _force_steps(n, mj, hand, law, observer, rot, pos, x0, jl, ja, qd):
    felt = observer.felt
    damping, gravity = law.gains[P_C : P_C + NQ], law.terms[T_GRAVITY : T_GRAVITY + 3]
    for _ in range(n):
        force_step(
            felt.state,
            felt.terms,
            felt.work,
            rot,
            pos,
            x0,
            jl,
            ja,
            qd,
            mj.ctrl,
            damping,
            1.0,
            gravity,
            observer.dt,
            hand,
            observer.state,
            observer.known,
            felt.feel,
            False,
        )


@njit(cache=True)
def _sample_loop(n, row, mj, contacts, hand, law, out, physics, push, observer):
    """n sample rows as a run takes them: after a step whose controller computed this q's tips."""
    tips_into(out.tips, mj.qpos[:NQ], hand)
    for _ in range(n):
        sample_into(row, True, mj, contacts, hand, law, out, physics, push, observer)


def held_grasp(seconds: float = 1.0):
    """A MujocoBackend holding the grasp (paper-steps run for `seconds`) and its state."""
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.scenario import load_scenario

    backend = MujocoBackend()
    backend.apply_scenario(load_scenario("hold"))
    backend.step(round(seconds / backend.dt))
    return backend, backend.get_state()


def bench_budget(calls: int = 2000, rounds: int = 7) -> dict:
    """Where a physics step of the pipeline goes, each piece timed in a compiled loop of its own at
    a held grasp (3 contacts): mj_step, the contact law, the controller, the observers' steps, a
    sample row (one per 4 steps at 1 kHz). Medians over interleaved rounds [us]."""
    backend, state = held_grasp()
    g = backend.kernel_groups()
    row = np.empty_like(backend.sample_row())
    batch = 40  # steps before the state is restored (the held torque keeps the grasp for that long)

    def mj_steps():
        for _ in range(calls // batch):
            backend.set_state(state)
            backend.raw_steps(batch)

    def restores():
        for _ in range(calls // batch):
            backend.set_state(state)

    def contact():
        _contact_law_loop(calls, g.mj, g.contacts, g.physics)

    def controller():
        _control_loop(calls, g.mj, g.hand, g.law, g.out)

    def observer():  # its step alone: the tips are the controller's
        _observer_loop(calls, g.mj, g.hand, g.observer)

    def force_observer():  # its step alone: the joint frames and tips are the controller's
        _force_loop(calls, g.mj, g.hand, g.law, g.observer)

    def sample():  # in a compiled loop, as the pipeline takes its samples (mj_record)
        _sample_loop(calls, row, g.mj, g.contacts, g.hand, g.law, g.out, g.physics, g.push, g.observer)

    funs = {
        "mj_step": mj_steps,
        "restore": restores,
        "contact_law": contact,
        "controller": controller,
        "observer": observer,
        "force_observer": force_observer,
        "sample": sample,
    }
    times = {name: [] for name in funs}
    for fun in funs.values():
        fun()
    for _ in range(rounds):
        for name, fun in funs.items():
            start = time.perf_counter()
            fun()
            times[name].append((time.perf_counter() - start) / calls * 1e6)
    us = {k: statistics.median(v) for k, v in times.items()}
    us["mj_step"] -= us.pop("restore")
    backend.set_state(state)
    return us


def bench_time(scrubs: int = 20) -> dict:
    """The history's size, and how fast a scrub redraws: from a viewer's `Time [s]` slider event
    to that viewer receiving /object_frame at the recorded pose (median and max over scrubs)."""
    from blindgrasp.app.loop import commands as cmd
    from blindgrasp.app.tools.viser_client import ViserTestClient, wait_until
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.scenario import load_scenario

    with contextlib.redirect_stdout(sys.stderr):
        app = build_app(MujocoBackend(), load_scenario("paper-steps"), port=0)
    loop = app.loop
    loop.submit(cmd.SetSpeed(8.0))
    loop.start()
    client = ViserTestClient(app.server.get_port())
    try:
        wait_until(lambda: loop.view.t > 5.0, timeout=60)
        slider = client.gui_uuid("Time [s]")
        latencies = []
        for k in range(scrubs):
            t = 0.5 + (k * 0.37) % 4.0
            recording = loop.view.recording
            row = recording.row(recording.search("t", t + 1e-9))
            goal = np.asarray(row["x"], dtype=float)
            seen = len(client.positions("/object_frame"))
            start = time.perf_counter()
            client.send("GuiUpdateMessage", uuid=slider, updates={"value": round(t, 2)})
            if wait_until(functools.partial(_drawn, client, goal, seen), timeout=5, poll=0.001):
                latencies.append((time.perf_counter() - start) * 1e3)
        row_bytes = loop.inspect(lambda state: state.recording.row_bytes)
        return {
            "history_bytes_per_sim_minute": row_bytes * round(60.0 / loop_sample_dt()),
            "history_bytes_per_sample": row_bytes,
            "scrub_latency_ms": float(np.median(latencies)) if latencies else None,
            "scrub_latency_max_ms": float(np.max(latencies)) if latencies else None,
            "scrubs_drawn": f"{len(latencies)}/{scrubs}",
        }
    finally:
        client.close()
        app.stop()


def _drawn(client, goal: np.ndarray, seen: int) -> bool:
    return any(np.allclose(p, goal, atol=1e-7) for p in client.positions("/object_frame")[seen:])


def loop_sample_dt() -> float:
    from blindgrasp.app.loop.simloop import SAMPLE_DT

    return SAMPLE_DT


SPEEDS = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0)  # bench_both's ladder


def bench_both(seconds: float = 8.0, quick: bool = False, speeds: tuple[float, ...] = SPEEDS) -> dict:
    """Both models in lockstep in the app: the real-time factor at 1x with two viewers, and the
    headroom: the largest speed of `speeds` that still holds (achieved within 5 % of the speed asked)."""
    at_1x = bench_app(seconds, models="both", fastest=False)
    from blindgrasp.app.loop import commands as cmd
    from blindgrasp.app.tools.viser_client import ViserTestClient
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends import make_models
    from blindgrasp.sim.scenario import load_scenario

    with contextlib.redirect_stdout(sys.stderr):
        app = build_app(make_models("both"), load_scenario("hold"), port=0)
    app.loop.start()
    viewers = [ViserTestClient(app.server.get_port()) for _ in range(2)]
    held = 0.0
    try:
        for viewer in viewers:
            viewer.gui_uuid("Pause")
        for speed in speeds:
            app.loop.submit(cmd.SetSpeed(speed))
            time.sleep(min(1.0, seconds / 3))  # the speed taken (a benchmark's own wait)
            t0, w0 = app.loop.view.t, time.perf_counter()
            time.sleep(min(1.5 if quick else 3.0, seconds / 2))
            achieved = (app.loop.view.t - t0) / (time.perf_counter() - w0)
            if achieved < 0.95 * speed:
                break
            held = speed
    finally:
        for viewer in viewers:
            viewer.close()
        with contextlib.redirect_stdout(sys.stderr):
            app.stop()
    return {
        "app_rtf_both": at_1x["app_rtf_two_clients"],
        "app_publish_hz_both": at_1x["app_publish_hz"],
        "app_cpu_cores_both": at_1x["app_cpu_cores"],
        "app_max_speed_both": held,
    }


@dataclass(frozen=True)
class Sizes:
    """How long each part of the bench measures: the full bench, --quick (noisier), and the smoke
    size a test runs to check the report's figures are what their definitions say (no timing)."""

    calls: int = 20000
    budget_calls: int = 2000
    rounds: int = 7
    pipeline_s: float = 6.0
    pipeline_rounds: int = 3
    paper_s: float = 6.0
    app_s: float = 8.0
    scrubs: int = 20
    both_s: float = 8.0
    speeds: tuple[float, ...] = SPEEDS
    sweep_s: float = 6.0
    sweep_rounds: int = 2
    observer_samples: int = 2000
    observer_rounds: int = 7


QUICK = Sizes(2000, 400, 3, 1.0, 1, 1.0, 3.0, 5, 3.0, SPEEDS, 2.0, 1, 200, 3)
SMOKE = Sizes(200, 100, 1, 0.2, 1, 0.2, 1.0, 2, 1.0, (1.0,), 0.05, 1, 50, 1)


def run_bench(quick: bool = False, sizes: Sizes | None = None) -> dict:
    """Every figure of the bench (README, Performance); sizes: Sizes() (the default), QUICK, SMOKE."""
    z = sizes or (QUICK if quick else Sizes())
    results: dict = {}
    results.update(bench_foundation(z.calls))
    budget = bench_budget(calls=z.budget_calls, rounds=z.rounds)
    results.update(bench_pipeline(z.pipeline_s, rounds=z.pipeline_rounds))
    from blindgrasp.sim.backends.mujoco import MujocoBackend

    per_step_us = 1e6 * MujocoBackend.DEFAULT_DT / results["mujoco_pipeline_rtf"]
    # The pipeline's cost per physics step against one mj_step of the held grasp (3 contacts and
    # noslip; the zero-torque reference of mujoco_pipeline_to_raw_ratio loses its contacts at once).
    results["mujoco_held_step_us"] = budget["mj_step"]
    results["mujoco_pipeline_step_us"] = per_step_us
    results["mujoco_pipeline_to_step_ratio"] = per_step_us / budget["mj_step"]
    results["mujoco_pipeline_to_contact_step_ratio"] = per_step_us / results["mj_step_us"]
    results["mujoco_budget_us_per_step"] = {
        "mj_step": budget["mj_step"],
        "contact_law": budget["contact_law"],
        "controller": budget["controller"],
        "observer (without the tips)": budget["observer"],
        "force observer (without the tips)": budget["force_observer"],
        "sample_row (1 in 4 steps)": budget["sample"] / 4,
        "the rest (Python per block, checks)": per_step_us
        - budget["mj_step"]
        - budget["contact_law"]
        - budget["controller"]
        - budget["observer"]
        - budget["force_observer"]
        - budget["sample"] / 4,
    }
    # The forces observer's step at a held grasp (control/force_observer.py: the momentum pass and
    # the three contact solves; the joint frames and tips are the controller's).
    results["force_observer_us"] = budget["force_observer"]
    results.update(bench_paper(z.paper_s))
    results.update(bench_app(z.app_s))
    results.update(bench_time(z.scrubs))
    results.update(bench_both(z.both_s, z is QUICK, z.speeds))
    results.update(bench_sweep(z.sweep_s, rounds=z.sweep_rounds))
    results["observer_us"] = bench_observer(z.observer_samples, rounds=z.observer_rounds)
    return results


def bench_observer(samples: int = 2000, rounds: int = 7) -> float:
    """The blind observer's cost per control step [us] (control/observer.py: observer_step, what the
    kernels run each control step: one solve of the six rolling rows and Heun's step; here with
    the tips too, which the kernels share with the controller), over samples near the paper's grasp."""
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.explain import observer_for

    backend = MujocoBackend()
    snap = backend.snapshot()
    rng = np.random.default_rng(0)
    qs = snap.q + rng.normal(0.0, 1e-3, (samples, snap.q.size))
    qds = rng.normal(0.0, 0.05, (samples, snap.q.size))
    observer = observer_for(backend, snap.x, snap.R, backend.dt)
    observer.start(snap.q, np.zeros_like(snap.q))
    observer.advance(qs[:2], qds[:2])  # compiled (or loaded from the cache) before the clock starts
    return per_call_us({"observer": lambda: observer.advance(qs, qds)}, 1, rounds)["observer"] / samples


SWEEP_SPEC = """scenario = "paper-steps"
backends = ["mujoco"]
duration = {duration}
[grid]
"setpoint.2.rotation_deg" = [0.5, 1.0, 2.0, 4.0]
"gains.f_d" = [0.8, 1.2]
"""


def bench_sweep(duration: float = 6.0, rounds: int = 2) -> dict:
    """An 8-point sweep of paper-steps on MuJoCo: 1 worker against 2 (throughput), and the sweep's
    wall time per point (1 worker, every file written) against a plain run of the same points on a
    warm backend, side by side; and the same points as one `blindgrasp run` command each."""
    import shutil
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from blindgrasp.sim.run import run_scenario
    from blindgrasp.sim.scenario import parse_scenario
    from blindgrasp.sim.study.pool import Engine, warm_backend
    from blindgrasp.sim.study.sweep import load_sweep, run_sweep

    folder = Path(tempfile.mkdtemp(prefix="blindgrasp-bench-sweep-"))
    try:
        spec = folder / "spec.toml"
        spec.write_text(SWEEP_SPEC.format(duration=duration))
        sweep = load_sweep(spec)
        backend = warm_backend("mujoco")
        walls = {"1": [], "2": [], "plain": []}
        for r in range(rounds):
            for workers in ("1", "2"):
                with Engine(int(workers)) as engine:
                    report = run_sweep(sweep, folder / f"out-{workers}-{r}", engine, figures=False)
                walls[workers].append(report.wall_s)
            start = time.perf_counter()
            for point in sweep.points:
                run_scenario(parse_scenario(point.table, str(spec)), backend)
            walls["plain"].append(time.perf_counter() - start)
        point = folder / "out-1-0" / "points" / "0000" / "scenario.toml"
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "blindgrasp",
                "run",
                "--scenario",
                str(point),
                "--out",
                str(folder / "cmd"),
                "--no-figures",
            ],
            check=True,
            capture_output=True,
        )
        command = time.perf_counter() - start
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    best = {k: min(v) for k, v in walls.items()}
    n = len(sweep.points)
    return {
        "sweep_points": n,
        "sweep_scaling_2_workers": best["1"] / best["2"],
        "sweep_overhead": best["1"] / best["plain"],
        "sweep_s_per_point_1_worker": best["1"] / n,
        "sweep_s_per_point_2_workers": best["2"] / n,
        "run_s_per_point_warm": best["plain"] / n,
        "run_command_s_per_point": command,
    }


def bench_paper(sim_seconds: float) -> dict:
    """The paper backend on paper-steps (physics + controller + logging at 1 kHz), one core."""
    from blindgrasp.sim.backends.paper import PaperBackend
    from blindgrasp.sim.run import run_scenario
    from blindgrasp.sim.scenario import load_scenario

    run_scenario(load_scenario("paper-steps"), PaperBackend(), duration=0.05)  # loads the kernels: not timed
    backend = PaperBackend()
    result = run_scenario(load_scenario("paper-steps"), backend, duration=sim_seconds)
    return {
        "paper_backend_rtf": result.summary["real_time_factor"],
        "paper_backend_dt": backend.dt,
        "paper_backend_drift_max": backend.drift_max,
    }


class _Shown:
    """A figure for the report: formatted as asked, or "n/a" when the bench could not measure it
    (None, or missing from a partial or older results file)."""

    def __init__(self, value) -> None:
        self.value = value

    def __format__(self, spec: str) -> str:
        return "n/a" if self.value is None else format(self.value, spec)

    def __truediv__(self, other: float) -> _Shown:
        return _Shown(None if self.value is None else self.value / other)

    def items(self):
        return self.value.items() if isinstance(self.value, dict) else ()


class _Figures(dict):
    def __missing__(self, key: str) -> _Shown:
        return _Shown(None)


def format_report(results: dict[str, float]) -> str:
    """The bench's figures in words (a figure that is None or missing reads "n/a")."""
    results = _Figures({k: _Shown(v) for k, v in results.items()})
    lines = [
        f"one raw mj_step at the paper keyframe : {results['mj_step_us']:8.2f} us"
        f"  ({results['mj_contacts_at_keyframe']} contacts)",
        f"one controller evaluation (u_s+u_x+u_r): {results['controller_us']:8.2f} us",
        f"controller / mj_step                  : {results['controller_to_step_ratio']:8.2f}  (target <= 1.0)",
        f"paper-steps pipeline real-time factor : {results['mujoco_pipeline_rtf']:8.2f}"
        "  (physics and controller at 4 kHz, logging at 1 kHz; target >= 12)",
        f"pipeline / raw mj_step (zero torques) : {results['mujoco_pipeline_to_raw_ratio']:8.2f}  (target <= 2)",
        f"pipeline / one held-grasp mj_step     : {results['mujoco_pipeline_to_step_ratio']:8.2f}  (target <= 1.5; "
        f"{results['mujoco_pipeline_step_us']:.2f} us vs {results['mujoco_held_step_us']:.2f} us)",
        "  per step [us]                       : "
        + ", ".join(f"{k} {v:.2f}" for k, v in results["mujoco_budget_us_per_step"].items()),
        f"  with the controller at 1 kHz        : rtf {results['mujoco_pipeline_rtf_control_1khz']:.2f}, "
        f"ratio {results['mujoco_pipeline_to_raw_ratio_control_1khz']:.2f}",
        "  summary change at 1 kHz            : "
        + ", ".join(f"{k} {v:.1%}" for k, v in results["control_1khz_summary_change"].items()),
        f"paper backend on paper-steps          : real-time factor {results['paper_backend_rtf']:.2f} (target >= 5; "
        f"dt {results['paper_backend_dt']:g} s, largest per-step constraint drift corrected "
        f"{results['paper_backend_drift_max']:.1e})",
        f"web app, 2 clients, 1x: real-time factor {results['app_rtf_two_clients']:.3f} (target 0.95-1.05), "
        f"publish {results['app_publish_hz']:.1f} Hz (>= 30)",
        f"  as fast as it can: real-time factor {results['app_max_rtf_two_clients']:.2f} (target >= 8), publish "
        f"{results['app_publish_hz_fastest']:.1f} Hz, server CPU {results['app_cpu_cores_fastest']:.2f} cores",
        f"  {results['app_bytes_per_s_per_client'] / 1e3:.1f} kB/s per client, gizmo -> x_d latency "
        f"{results['app_target_latency_ms']:.2f} ms median, {results['app_target_latency_p99_ms']:.2f} ms p99, "
        f"{results['app_target_latency_max_ms']:.2f} ms max "
        f"(< 50; {results['app_targets_applied']} applied), server process CPU {results['app_cpu_cores']:.2f} cores",
        f"both models side by side, 2 clients: real-time factor {results['app_rtf_both']:.3f} at 1x (target >= 1), "
        f"holds up to {results['app_max_speed_both']:g}x, server CPU {results['app_cpu_cores_both']:.2f} cores",
        f"sweep of {results['sweep_points']} points: 2 workers / 1 worker throughput "
        f"{results['sweep_scaling_2_workers']:.2f} (target >= 1.7), wall per point over a plain run "
        f"{results['sweep_overhead']:.3f} (target <= 1.10; {results['sweep_s_per_point_1_worker']:.3f} s vs "
        f"{results['run_s_per_point_warm']:.3f} s; one `blindgrasp run` command "
        f"{results['run_command_s_per_point']:.2f} s)",
        f"blind observer (control/observer.py)  : {results['observer_us']:8.2f} us per control step (4 kHz)",
        f"forces observer (force_observer.py)   : {results['force_observer_us']:8.2f} us per control step (4 kHz)",
        f"history: {results['history_bytes_per_sim_minute'] / 1e6:.1f} MB per simulated minute "
        f"({results['history_bytes_per_sample']} B a sample); scrub -> redrawn {results['scrub_latency_ms']:.1f} ms "
        f"median, {results['scrub_latency_max_ms']:.1f} ms max (< 100; {results['scrubs_drawn']} drawn)",
    ]
    return "\n".join(lines)


def _two_clients(port: int, seconds: float, x_m0: list[float] | None, out) -> None:
    """Child process: two headless viewers, their panels built ("ready" is put on `out`), for
    `seconds`; if x_m0 is given, one drags the target every 0.2 s, each time to a new place (a drag
    that is lost is then missing, not matched to a later drag to the same place)."""
    from blindgrasp.app.tools.viser_client import ViserTestClient

    clients = [ViserTestClient(port), ViserTestClient(port)]
    for c in clients:
        c.gui_uuid("Pause")  # the whole panel has arrived
        c.owner("/target")  # and the viewer's gizmo (a drag waits for it)
    out.put("ready")
    start_bytes = [c.bytes_received for c in clients]
    start = time.monotonic()
    sent = []
    k = 0
    while time.monotonic() - start < seconds:
        if x_m0 is not None:
            k += 1
            goal = [x_m0[0], x_m0[1] + 1e-5 * k, x_m0[2]]  # 10 um apart: within the clamp for 150 drags
            sent.append((time.monotonic(), goal))
            clients[0].drag_target(goal)
        time.sleep(0.2)
    wall = time.monotonic() - start
    out.put(
        {
            "bytes_per_s": [(c.bytes_received - b) / wall for c, b in zip(clients, start_bytes, strict=True)],
            "sent": sent,
        }
    )
    for c in clients:
        c.close()


def _with_two_viewers(app, seconds: float, drag: bool) -> dict:
    """Two viewers (another process) on the app for `seconds` once their panels are built: the
    real-time factor, the publish rate, the server's CPU, and what the viewers report."""
    import multiprocessing as mp
    import resource

    loop = app.loop
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    x_m0 = loop.view.grasp_frame[0].tolist() if drag else None
    child = ctx.Process(target=_two_clients, args=(app.server.get_port(), seconds, x_m0, out))
    child.start()
    assert out.get(timeout=120) == "ready"
    t0, sim0, pubs0 = time.perf_counter(), loop.view.t, loop.publish_count
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    result = out.get(timeout=seconds + 60)
    wall = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    sim1, pubs1 = loop.view.t, loop.publish_count
    child.join(30)
    cpu = (cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime) / wall
    return {**result, "rtf": (sim1 - sim0) / wall, "publish_hz": (pubs1 - pubs0) / wall, "cpu": cpu}


def bench_app(seconds: float = 8.0, models: str = "mujoco", fastest: bool = True) -> dict:
    """The web app (MuJoCo, or both models side by side) with two headless viewers connected: at
    1x while one drags the target (the latency from a drag sent to the target applied), then at
    "As fast as it can"."""
    from blindgrasp.app.loop import commands as cmd
    from blindgrasp.app.web.server import build_app
    from blindgrasp.sim.backends import make_models
    from blindgrasp.sim.scenario import load_scenario

    with contextlib.redirect_stdout(sys.stderr):  # viser's banner: keep stdout for the report / JSON
        app = build_app(make_models(models), load_scenario("hold"), port=0)
    applied: list[tuple[float, np.ndarray]] = []  # (time.monotonic(), x_d): the same clock as the viewers'
    app.loop.on_targets(lambda targets: applied.append((time.monotonic(), targets.x_d.copy())))
    app.loop.start()
    try:
        at_1x = _with_two_viewers(app, seconds, drag=True)
        if fastest:
            app.loop.submit(cmd.SetSpeed(cmd.MAX_SPEED))
        fastest = _with_two_viewers(app, seconds, drag=False) if fastest else {}
    finally:
        with contextlib.redirect_stdout(sys.stderr):
            app.stop()
    latencies = []
    for t_sent, goal in at_1x["sent"]:
        later = [t for t, x_d in applied if t >= t_sent and np.allclose(x_d, goal, atol=1e-12)]
        if later:
            latencies.append((later[0] - t_sent) * 1e3)
    return {
        "app_rtf_two_clients": at_1x["rtf"],
        "app_max_rtf_two_clients": fastest.get("rtf"),
        "app_publish_hz": at_1x["publish_hz"],
        "app_publish_hz_fastest": fastest.get("publish_hz"),
        "app_bytes_per_s_per_client": float(np.mean(at_1x["bytes_per_s"])),
        "app_target_latency_ms": float(np.median(latencies)) if latencies else None,
        "app_target_latency_max_ms": float(np.max(latencies)) if latencies else None,
        "app_target_latency_p99_ms": float(np.percentile(latencies, 99)) if latencies else None,
        "app_targets_applied": f"{len(latencies)}/{len(at_1x['sent'])}",
        "app_cpu_cores": at_1x["cpu"],
        "app_cpu_cores_fastest": fastest.get("cpu"),
    }
