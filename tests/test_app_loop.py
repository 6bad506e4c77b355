"""The simulation thread on its own: speed, pause, divergence, the bounded recording, export."""

import io
import time

import numpy as np
import pytest

from app.loop import SimLoop
from app.panel import export_bytes
from control import Gains, Targets
from control.gains import clamp_targets
from control.rotations import rotation_about
from sim.mujoco_backend import MujocoBackend
from sim.run import TRAJECTORY
from sim.scenario import load_scenario
from tests.conftest import wait_until


@pytest.fixture
def loop():
    sim = SimLoop(MujocoBackend(), load_scenario("hold"))
    sim.start()
    yield sim
    sim.stop()


def test_runs_at_the_chosen_speed(loop):
    loop.request("speed", 2.0)
    time.sleep(0.3)
    t0, w0 = loop.backend.time, time.monotonic()
    time.sleep(1.5)
    rate = (loop.backend.time - t0) / (time.monotonic() - w0)
    assert rate == pytest.approx(2.0, rel=0.1)
    assert loop.achieved_rtf == pytest.approx(2.0, rel=0.15)
    assert loop.publish_count > 30


def test_divergence_pauses_keeps_last_state_and_reset_recovers(loop):
    loop.request("gains", Gains(f_d=20.0))  # crushes the fingertips through the object
    assert wait_until(lambda: loop.status.level == "error", timeout=20)
    assert not loop.running and "went through the object" in loop.status.text
    last = loop.last_snapshot
    assert np.all(np.isfinite(last.x)) and np.all(last.dr < 0.010)  # the last good state is kept
    loop.request("gains", Gains())
    loop.request("reset")
    loop.request("play")
    assert wait_until(lambda: loop.running and loop.backend.time > 0.2)
    assert loop.status.level != "error"


def test_timeline_runs_the_scenario(loop):
    loop.request("scenario", load_scenario("x-step"))
    loop.request("speed", 8.0)
    loop.request("timeline")
    assert wait_until(lambda: loop.backend.time > 1.0, timeout=20)
    x_m0 = loop.backend.grasp_frame[0]
    np.testing.assert_allclose(loop.backend.targets.x_d, x_m0 + [0.002, 0.0, 0.0])
    assert loop.target_source == "timeline"


def test_export_while_running_loads_back(loop):
    time.sleep(0.5)
    data = loop.recording.data(names=TRAJECTORY)  # taken while the sim thread appends
    n = len(data["t"])
    with np.load(io.BytesIO(export_bytes(data, "npz"))) as npz:
        assert set(npz.files) == set(TRAJECTORY)
        assert npz["q"].shape == (n, 13) and npz["R"].shape == (n, 3, 3)
        assert np.all(np.diff(npz["t"]) > 0)
    csv = export_bytes(data, "csv").decode().splitlines()
    assert csv[0].startswith("t,q_0") and len(csv) == n + 1


def test_targets_outside_the_workspace_are_clamped():
    backend = MujocoBackend()
    x_m0, r0 = backend.grasp_frame
    far = Targets(x_m0 + [0.0, 0.0, 0.2], rotation_about((1, 0, 0), 80.0) @ r0)
    clamped, note = clamp_targets(far, backend.grasp_frame)
    assert note and "x_d clamped" in note and "R~_d clamped" in note
    assert np.linalg.norm(clamped.x_d - x_m0) == pytest.approx(0.015)
    np.testing.assert_allclose(clamped.x_d - x_m0, [0.0, 0.0, 0.015], atol=1e-15)  # same direction
    turn = clamped.r_d @ r0.T  # 30 deg about the same axis
    np.testing.assert_allclose(turn, rotation_about((1, 0, 0), 30.0), atol=1e-12)
    near = Targets(x_m0 + [0.0, 0.001, 0.0], r0)
    assert clamp_targets(near, backend.grasp_frame) == (near, None)
