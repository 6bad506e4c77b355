"""The forces observer on the page (issue 31, part 5): the estimated force arrows beside the true
ones, each finger's felt force and cone use in the Mismatch read-out, the plot "Contact force:
estimated vs true", the reflex's switch, and all of them in the history, the HTML replay and the
page's exports. The page itself, in Chromium: tests/test_page.py."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from blindgrasp.app.loop.history import history_columns
from blindgrasp.app.web.export import export_names
from blindgrasp.app.web.panel.plots import PLOTS, force_series
from blindgrasp.app.web.panel.readouts import felt_lines
from blindgrasp.app.web.panel.terms import TERM_LABELS
from blindgrasp.app.web.replay import replay_html
from blindgrasp.app.web.scene import FORCE_SCALE, HandScene, estimated_force_arrows, face_axes_world
from blindgrasp.control.kinematics import FINGERS
from blindgrasp.sim.recording import snapshot_from_row
from blindgrasp.sim.run import FELT
from blindgrasp.sim.views import (
    ESTIMATED_FORCE_BESIDE,
    ESTIMATED_FORCE_COLORS,
    FINGER_COLORS,
    FORCE_MIN_LENGTH,
    FORCE_ZERO_N,
    TERM_MIN_LENGTH,
    force_arrow_ends,
)
from tests.observed_runs import observed
from tests.test_estimate_view import _replay_messages


@pytest.fixture(scope="module")
def run():
    """The z-tap on MuJoCo (shared with tests/test_force_observer.py when on one worker): a middle
    tip that slips, flagged."""
    return observed("hard-tap", "mujoco")


def _snapshot(data, i):
    return snapshot_from_row({k: v[i] for k, v in data.items()})


def _flagged(data) -> int:
    """A sample with the middle finger flagged."""
    (rows,) = np.nonzero(data["slip_flag"][:, 1] > 0.5)
    assert rows.size, "no flag in the z-tap"
    return int(rows[0])


def test_the_estimated_arrows_stand_beside_the_true_ones(run, server, kinematics):
    """/contacts_estimated: each tip's whole felt force on the object (-F_j, from f_est in the
    estimated face's axes), FORCE_SCALE long (at least FORCE_MIN_LENGTH), ESTIMATED_FORCE_BESIDE
    along the face from the true arrow's start, in the finger's colour made paler; its normal part
    is the true arrow's within the estimate's error (where it is drawn at scale); hidden without an
    estimate."""
    data = run.data
    scene = HandScene(server, kinematics, (data["x_m"][0], data["r_virtual"][0]))
    nodes = server.scene._handle_from_node_name
    felt, true = nodes["/contacts_estimated"], nodes["/contacts"]
    colors = np.asarray(felt.colors).reshape(-1, 3)[:3]
    np.testing.assert_array_equal(colors, ESTIMATED_FORCE_COLORS)
    assert (colors > np.asarray(FINGER_COLORS)).all()  # paler, every channel
    for i in (1000, _flagged(data)):
        snap = _snapshot(data, i)
        scene.update(snap)
        assert felt.visible
        start, end = felt.points[:, 0], felt.points[:, 1]
        axes, true_axes = face_axes_world(snap.R_est), face_axes_world(snap.R)
        np.testing.assert_allclose(start, snap.contact_point + ESTIMATED_FORCE_BESIDE * true_axes[:, 1], atol=1e-7)
        world = np.einsum("jc,jcx->jx", snap.f_est, axes)
        np.testing.assert_allclose(end - start, force_arrow_ends(0.0, -world) - 1e-5 * axes[:, 0], atol=1e-7)
        np.testing.assert_allclose(true.points[:, 0], snap.contact_point, atol=1e-7)  # the true ones where they were
        pressed = np.einsum("jx,jx->j", start - end, true_axes[:, 0]) / FORCE_SCALE  # the drawn normal force [N]
        at_scale = np.linalg.norm(world, axis=1) * FORCE_SCALE >= FORCE_MIN_LENGTH  # (not lengthened)
        assert at_scale.sum() >= 2
        np.testing.assert_allclose(pressed[at_scale], snap.f_true[at_scale, 0], rtol=0.05)
        np.testing.assert_allclose(pressed[at_scale], snap.f[at_scale], rtol=0.05)
    # No estimate: hidden, never drawn at a wrong place.
    scene.update(dataclasses.replace(snap, f_est=np.full((3, 3), np.nan)))
    assert not felt.visible and estimated_force_arrows(dataclasses.replace(snap, f_est=np.full((3, 3), np.nan))) is None
    scene.update(snap)
    assert felt.visible


def test_the_readout_and_the_plot_carry_the_felt_forces(run):
    data = run.data
    for i in (1000, _flagged(data)):
        snap = _snapshot(data, i)
        table = "\n".join(felt_lines(SimpleNamespace(snapshots={"mujoco": snap}), "mujoco"))
        for j, finger in enumerate(FINGERS):
            t_est, t_true = np.linalg.norm(snap.f_est[j, 1:]), np.linalg.norm(snap.f_true[j, 1:])
            row = (
                f"| {finger} | {snap.f_est[j, 0]:.3f} / {snap.f_true[j, 0]:.3f} | {t_est:.3f} / {t_true:.3f} "
                f"| {snap.cone_use[j]:.2f} | {'**slips**' if snap.slip_flag[j] else ''} |"
            )
            assert row in table, f"{row!r} not in\n{table}"
        assert ("**slips**" in table) == bool(snap.slip_flag.any())
    assert "**slips**" in table
    before = dataclasses.replace(snap, f_est=np.full((3, 3), np.nan))
    assert felt_lines(SimpleNamespace(snapshots={"mujoco": before}), "mujoco") == []
    # The plot: f_n true / estimated, |f_t| true / estimated per finger, 0 without an estimate.
    title, labels, colors, dashed = PLOTS["forces"]
    assert title == "Contact force: estimated vs true"
    assert len(labels) == len(colors) == 12 and set(dashed) == {3, 4, 5, 9, 10, 11}
    w = {k: data[k][:2000] for k in ("t", "f_est", "f_true")}
    w["f_est"] = w["f_est"].copy()
    w["f_est"][0] = np.nan
    series = force_series(w)
    np.testing.assert_array_equal(series[0], w["f_true"][:, 0, 0])
    np.testing.assert_array_equal(series[4][1:], w["f_est"][1:, 1, 0])
    np.testing.assert_allclose(series[10][1:], np.linalg.norm(w["f_est"][1:, 1, 1:], axis=1))
    assert all(np.isfinite(s).all() for s in series) and series[4][0] == 0.0


def test_the_history_replay_and_exports_carry_them(run, kinematics):
    """The app's history records every felt column, the page's CSV and npz have them as
    `blindgrasp run` does, the reflex has its switch, and the HTML replay draws the arrows."""
    assert {k for k in FELT} <= set(history_columns({"mujoco": SimpleNamespace(state_size=1)}))
    names = export_names({"mujoco": None, "paper": None}, "mujoco")
    assert set(FELT) <= set(names) and {f"paper:{k}" for k in FELT} <= set(names)
    assert "reflex" in TERM_LABELS
    data = run.data
    frames = [{"mujoco": _snapshot(data, i)} for i in (0, 1000, _flagged(data))]
    messages = _replay_messages(replay_html(frames, kinematics, (data["x_m"][0], data["r_virtual"][0])))
    named = [m for m in messages if m.get("name") == "/contacts_estimated"]
    shown = [m["visible"] for m in named if m.get("type") == "SetSceneNodeVisibilityMessage"]
    assert shown and shown[-1], "no estimated arrows in the replay"
    assert any("points" in m.get("updates", {}) for m in named), "the estimated arrows do not move in the replay"


def test_a_short_force_is_drawn_at_a_readable_length(server, kinematics):
    """force_arrow_ends: FORCE_SCALE m per N, but a force of FORCE_ZERO_N or more never shorter than
    the minimum, its direction kept; less than that (a finger that let go) drawn as it is. On the
    scene, 1 s into MuJoCo's grasp: each pressing finger's /contacts arrow at least
    FORCE_MIN_LENGTH, each term arrow of /term_forces (F_s, F_x, F_r) that is not zero at least
    TERM_MIN_LENGTH from its tip's centre (out of the tip's sphere), along its force; there, at
    scale, the green F_s ends less than FORCE_MIN_LENGTH out of the tip (its head half inside it)."""
    from blindgrasp.sim.backends.mujoco import MujocoBackend

    at = np.array([0.01, 0.02, 0.03])
    forces = np.array([[1.0, 0.0, 0.0], [0.0, -0.1, 0.0], [0.03, 0.04, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.5e-3]])
    ends = force_arrow_ends(np.tile(at, (5, 1)), forces)
    np.testing.assert_allclose(ends[0] - at, [FORCE_SCALE, 0.0, 0.0], atol=1e-15)  # long enough: at scale
    np.testing.assert_allclose(ends[1] - at, [0.0, -FORCE_MIN_LENGTH, 0.0], atol=1e-15)  # 2 mm: lengthened
    np.testing.assert_allclose(ends[2] - at, FORCE_MIN_LENGTH * np.array([0.6, 0.8, 0.0]), atol=1e-15)
    np.testing.assert_array_equal(ends[3], at)  # nothing stays nothing
    np.testing.assert_allclose(ends[4] - at, [0.0, 0.0, 0.5e-3 * FORCE_SCALE], atol=1e-15)  # under FORCE_ZERO_N
    assert np.linalg.norm(forces[4]) < FORCE_ZERO_N <= np.linalg.norm(forces[1])
    np.testing.assert_allclose(force_arrow_ends(at, [0.1, 0, 0], 0.02) - at, [0.02, 0, 0], atol=1e-15)

    backend = MujocoBackend()
    grasp = backend.checked_snapshot()
    backend.step(round(1.0 / backend.dt))
    snap = backend.checked_snapshot()
    assert (np.linalg.norm(snap.tip_forces[0], axis=1) * FORCE_SCALE < TERM_MIN_LENGTH).all(), "F_s is long here"
    scene = HandScene(server, kinematics, (grasp.x_m, grasp.r_virtual))
    nodes = server.scene._handle_from_node_name
    scene.update(snap, show_forces=True)
    terms = np.asarray(nodes["/term_forces"].points).reshape(9, 2, 3)
    forces = snap.tip_forces.reshape(9, 3)
    drawn = terms[:, 1] - terms[:, 0]
    np.testing.assert_allclose(terms[:, 0], np.tile(snap.x0, (3, 1)), atol=1e-7)
    for k in range(9):
        size = np.linalg.norm(forces[k])
        if size < FORCE_ZERO_N:
            continue
        length = np.linalg.norm(drawn[k])
        assert length >= TERM_MIN_LENGTH - 1e-6, f"term {k // 3}, finger {k % 3}: {length * 1e3:.1f} mm"
        assert length == pytest.approx(max(TERM_MIN_LENGTH, size * FORCE_SCALE), rel=1e-5)
        np.testing.assert_allclose(drawn[k] / length, forces[k] / size, atol=1e-5)  # along the force
    contacts = np.asarray(nodes["/contacts"].points).reshape(3, 2, 3)
    for j in np.nonzero(snap.f > 0)[0]:
        along = -(contacts[j, 1] - contacts[j, 0]) @ snap.contact_normal[j]
        assert along == pytest.approx(max(FORCE_MIN_LENGTH, snap.f[j] * FORCE_SCALE) + 1e-5, rel=1e-4)
