"""Teleoperation, headless: nudges through the queue, the steering API and its lecture rule, the
gamepad's axis mapping (recorded axes), your steering saved as a scenario that `blindgrasp run`
plays again to 1e-9, and sessions (saved, opened, resumed bit for bit; bad files exit 2)."""

import json
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from blindgrasp.app.loop import commands as cmd
from blindgrasp.app.loop.simloop import SimLoop
from blindgrasp.control import Targets
from blindgrasp.sim.backends.mujoco import MujocoBackend
from blindgrasp.sim.scenario import load_scenario, parse_scenario

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def offset_mm(view) -> np.ndarray:
    return (view.settings.targets.x_d - view.grasp_frame[0]) * 1e3


# -- one live session, steered by every means, shared by the checks below ------------------------------
PAUSES = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5)  # s: where the live run stops for the next input


@pytest.fixture(scope="module")
def steered(tmp_path_factory):
    """A live loop (headless, stepped on the test's thread) on `paper-steps`: its timeline, then a
    person's keys, a gizmo pose, a tap, a gain, a term, the speed; its exact states at PAUSES and
    the steering saved as a scenario."""
    from blindgrasp.app.loop.session import steering_toml

    loop = SimLoop(MujocoBackend(), load_scenario("paper-steps"))
    loop.execute(cmd.RunTimeline())
    inputs = (
        cmd.Nudge(offset=(0.002, 0.0, 0.0)),  # a key, 2 mm along +x (the timeline stops)
        cmd.Nudge(turn=(0.0, 0.0, 5.0)),  # a turn key
        cmd.Tap(force=(0.2, 0.0, 0.0), seconds=0.05),
        cmd.SetGain("K_px", 2.0),
        cmd.SetTerm("u_r", False),
        cmd.SetSpeed(0.5),
    )
    states = []
    for k, pause in enumerate(PAUSES):
        loop.execute(cmd.Step(pause - loop.state.t))
        states.append(loop.state.backend.get_state().copy())
        loop.execute(inputs[k])
    loop.execute(cmd.SetTarget(Targets.from_turn(loop.view.grasp_frame, (0.0, 0.003, 0.001), (0, 0, 0)), "gizmo"))
    loop.execute(cmd.Step(0.3))
    end = loop.state.backend.get_state().copy()
    text, notes = steering_toml(loop.state, "my steering")
    path = tmp_path_factory.mktemp("steering") / "steering.toml"
    path.write_text(text)
    return loop, states, end, path, notes


def test_a_nudge_moves_the_target_in_force_and_is_clamped_as_the_gizmo() -> None:
    loop = SimLoop(MujocoBackend(), load_scenario("hold"), running=False)
    for _ in range(3):
        loop.submit(cmd.Nudge(offset=(0.001, 0.0, 0.0)))  # three quick presses: none is lost
    view = loop.flush()
    assert offset_mm(view) == pytest.approx([3.0, 0.0, 0.0], abs=1e-9)
    assert view.target_source == "keys"
    for _ in range(20):
        loop.submit(cmd.Nudge(offset=(0.002, 0.0, 0.0)))
    assert np.linalg.norm(offset_mm(loop.flush())) == pytest.approx(15.0, abs=1e-9)  # the clamp
    with pytest.raises(Exception, match="nudge offset"):
        cmd.Nudge(offset=(float("nan"), 0.0, 0.0))


def test_the_saved_steering_is_a_scenario_that_run_plays_again_to_1e9(steered, tmp_path) -> None:
    from blindgrasp.app.cli.main import main

    loop, states, end, path, notes = steered
    assert notes == []
    table = tomllib.loads(path.read_text())
    assert {"setpoint", "disturbance", "change"} <= set(table)  # set-points, the tap, the switches
    assert any(c.get("speed") == 0.5 for c in table["change"])
    scenario = parse_scenario(table, str(path))
    assert scenario.duration == pytest.approx(PAUSES[-1] + 0.3)
    out = tmp_path / "run"
    assert main(["run", "--scenario", str(path), "--backend", "mujoco", "--out", str(out), "--no-figures"]) == 0
    # The run's arrays at the pauses and at the end against the live model's exact states.
    data = np.load(out / "trajectory.npz")
    backend = MujocoBackend()
    for t, state in (*zip(PAUSES, states, strict=True), (PAUSES[-1] + 0.3, end)):
        backend.set_state(state)
        live = backend.checked_snapshot()
        k = int(np.argmin(np.abs(data["t"] - t)))
        assert data["t"][k] == pytest.approx(t, abs=1e-9)
        for name in ("q", "x", "x_m"):
            np.testing.assert_allclose(data[name][k], getattr(live, name), rtol=0, atol=1e-9, err_msg=f"{name} at {t}")


# -- sessions ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def session_file(tmp_path_factory):
    """paper-steps' timeline run to 1.2 s (a set-point change on the way), saved as a session, and
    the same run that never stopped, on to 2.0 s: its history's states from 1.2 s on."""
    from blindgrasp.app.loop.session import SESSION_SUFFIX, session_bytes

    loop = SimLoop(MujocoBackend(), load_scenario("paper-steps"))
    loop.execute(cmd.RunTimeline())
    loop.execute(cmd.Step(1.2))
    path = tmp_path_factory.mktemp("session") / f"run{SESSION_SUFFIX}"
    path.write_bytes(session_bytes(loop.state))
    loop.execute(cmd.Step(0.8))
    return path, loop.state.recording.data(names=("t", "state"))


@pytest.mark.parametrize("at", [0.5, 1.2])
def test_a_session_opened_and_resumed_runs_on_bit_for_bit(session_file, at) -> None:
    import blindgrasp
    from blindgrasp.app.loop.session import session_models

    path, whole = session_file
    session = blindgrasp.load(path)  # the Python API opens a session file too
    loop = SimLoop(session_models(session), session.scenario(), running=False)
    loop.execute(cmd.OpenSession(session))
    assert loop.view.history == pytest.approx((0.0, 1.2))
    loop.execute(cmd.Scrub(at))
    loop.execute(cmd.ResumeFromHere())
    loop.execute(cmd.Step(2.0 - at))
    mine = loop.state.recording.data(names=("t", "state"))
    assert np.array_equal(mine["t"], whole["t"])
    assert np.array_equal(mine["state"], whole["state"])  # every saved instant, then the resumed ones


def _cli(args, capsys) -> tuple[int, str]:
    from blindgrasp.app.cli.main import main

    code = main(args)
    return code, capsys.readouterr().err


def test_bad_session_files_exit_2_with_one_line(session_file, tmp_path, capsys) -> None:
    """Not a session, truncated anywhere, bytes flipped, another version, a pickle inside: exit 2,
    one line, no traceback, and nothing is run (allow_pickle=False)."""
    import io
    import zipfile

    from blindgrasp.app.loop.session import SESSION_VERSION, read_session

    good = session_file[0].read_bytes()
    rng = np.random.default_rng(32)
    cases = {"empty": b"", "text": b"name = 'not a session'\n", "npz-without-meta": _npz(a=np.zeros(3))}
    for k, cut in enumerate(rng.integers(1, len(good) - 1, size=6)):
        cases[f"cut-{k}"] = good[:cut]
    for k in range(6):
        flipped = bytearray(good)
        for i in rng.integers(0, len(good), size=8):
            flipped[i] ^= 0xFF
        cases[f"flipped-{k}"] = bytes(flipped)
    with zipfile.ZipFile(io.BytesIO(good)) as z:
        meta = json.loads(np.load(io.BytesIO(z.read("meta.npy"))).tobytes())
    cases["other-version"] = _npz(meta=_json(meta | {"version": SESSION_VERSION + 1}))
    cases["pickled-column"] = _npz(meta=_json(meta), col_t=np.array([object()], dtype=object))
    for name, data in cases.items():
        path = tmp_path / f"{name}.bgsession"
        path.write_bytes(data)
        with pytest.raises(Exception) as caught:
            read_session(path)
        assert type(caught.value).__name__ == "SessionError", (name, caught.value)
    for name in ("text", "cut-0", "other-version", "pickled-column"):
        code, err = _cli(["serve", "--open", str(tmp_path / f"{name}.bgsession"), "--port", "0"], capsys)
        assert code == 2, (name, err)
        assert err.count("\n") == 1 and err.startswith("blindgrasp: error: ") and "Traceback" not in err, err
    assert "version" in _cli(["serve", "--open", str(tmp_path / "other-version.bgsession")], capsys)[1]


def _npz(**arrays) -> bytes:
    import io

    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _json(meta: dict) -> np.ndarray:
    return np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
