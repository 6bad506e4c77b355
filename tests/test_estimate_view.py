"""The estimate and the explanation on the page (issue 19, part 4): the /estimated_frame and the
face arrows in the scene, the per-finger Mismatch read-out, and both in the HTML replay."""

import base64
import dataclasses
import re
from types import SimpleNamespace

import msgspec
import numpy as np
import pytest
import zstandard

from blindgrasp.app.web.panel.readouts import explanation, explanation_lines
from blindgrasp.app.web.replay import replay_html
from blindgrasp.app.web.scene import FRAME_COLORS, OBJECT_SIZE, ROLL_LIFT, ROLL_SCALE, HandScene
from blindgrasp.control.kinematics import FINGERS
from blindgrasp.control.rotations import matrix_to_quat, rotation_from_vector_deg
from blindgrasp.sim.backends.fingertip import FACE_AXIS, FACE_SIGN
from blindgrasp.sim.explain import observer_errors, roll, roll_vectors, shares
from blindgrasp.sim.recording import snapshot_from_row
from tests.observed_runs import observed

ROWS = (0, 1000, 4100, -1)  # the grasp, 1 s, just after the rotation step, the end (of 6 s at 1 kHz)


def _snapshot(data: dict, i: int):
    return snapshot_from_row({k: v[i] for k, v in data.items()})


@pytest.fixture(scope="module")
def run():
    return observed("paper-steps", "mujoco")


def test_the_readout_is_the_explanation_of_the_recorded_run(run):
    """Per finger, the page's rolled mm, slipped mm and share, and "together", are sim/explain.py's
    numbers for the recorded run (the batch form, 1e-9), and the table prints them."""
    data = run.data
    rows = [i % len(data["t"]) for i in ROWS]
    split = shares({k: v[rows] for k, v in data.items()})
    rolled = roll(data)
    estimate_deg = observer_errors(data)[0]
    grasp = _snapshot(data, 0)
    for k, i in enumerate(rows):
        view = SimpleNamespace(snapshots={"mujoco": _snapshot(data, i)}, references={"mujoco": grasp})
        why = explanation(view, "mujoco")
        np.testing.assert_allclose(why["rolled"], np.linalg.norm(rolled[i], axis=1), rtol=0, atol=1e-9)
        np.testing.assert_allclose(why["rolled"], np.linalg.norm(data["roll"][i], axis=1), rtol=0, atol=1e-9)
        np.testing.assert_allclose(why["slip"], data["slip"][i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(why["share"], split["share"][k], rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            [why["angle"], why["together"]], [split["angle"][k], split["together"][k]], rtol=0, atol=1e-9
        )
        if why["estimate_deg"] is not None:
            assert why["estimate_deg"] == pytest.approx(estimate_deg[i], abs=1e-9)
        table = "\n".join(explanation_lines(view, "mujoco"))
        for j, finger in enumerate(FINGERS):
            row = (
                f"| {finger} | {np.linalg.norm(rolled[i, j]) * 1e3:.2f} | {data['slip'][i, j] * 1e3:.2f} | "
                f"{split['share'][k, j]:.2f} |"
            )
            assert row in table, f"{row!r} not in\n{table}"
        assert f"| together | | | {split['together'][k]:.2f} |" in table
    # The last row is the end of the run: the summary's roll_m and slip_m.
    np.testing.assert_allclose(why["rolled"], run.summary["roll_m"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(why["slip"], run.summary["slip_m"], rtol=0, atol=1e-9)
    assert why["rolled"].max() > 1e-3 and why["angle"] > 5.0  # millimetres and degrees: not a zero test


def _with_estimate(snap, x_est, R_est):
    return dataclasses.replace(snap, x_est=np.asarray(x_est, float), R_est=np.asarray(R_est, float))


def test_the_estimated_frame_and_the_face_arrows(run, server, kinematics):
    data = run.data
    scene = HandScene(server, kinematics, (data["x_m"][0], data["r_virtual"][0]))
    nodes = server.scene._handle_from_node_name
    frame, label = nodes["/estimated_frame"], nodes["/estimated_frame/label"]
    assert label.text == "estimated"
    assert tuple(nodes["/estimated_frame/origin"].origin_color) == FRAME_COLORS["estimated"]
    assert np.all(nodes["/estimated_frame/axes"].colors == FRAME_COLORS["estimated"])
    grasp, snap = _snapshot(data, 0), _snapshot(data, -1)
    scene.update(snap, reference=grasp)
    np.testing.assert_allclose(frame.position, data["x_est"][-1])
    np.testing.assert_allclose(np.abs(frame.wxyz @ matrix_to_quat(data["R_est"][-1])), 1.0, atol=1e-9)
    assert frame.visible
    # It follows the estimate, and only the estimate: the true frame stays where it is.
    moved = _with_estimate(snap, snap.x + [0.004, 0.0, -0.002], rotation_from_vector_deg([0.0, 0.0, 10.0]) @ snap.R)
    scene.update(moved, reference=grasp)
    np.testing.assert_allclose(frame.position, moved.x_est)
    np.testing.assert_allclose(np.abs(frame.wxyz @ matrix_to_quat(moved.R_est)), 1.0, atol=1e-9)
    np.testing.assert_allclose(nodes["/object_frame"].position, snap.x)
    # No estimate (NaN): hidden, not drawn at a wrong pose.
    scene.update(_with_estimate(snap, np.full(3, np.nan), np.full((3, 3), np.nan)), reference=grasp)
    assert not frame.visible
    scene.update(snap, reference=grasp)
    assert frame.visible
    # The face arrows: from the grasp-time contact point, on the object, ROLL_SCALE times its roll.
    arrows = nodes["/object/roll"]
    assert arrows.visible
    start, end = arrows.points[:, 0], arrows.points[:, 1]
    np.testing.assert_allclose(end - start, ROLL_SCALE * roll_vectors(data["roll"][-1]), atol=2e-6)
    c = np.einsum("ik,ji->jk", data["R"][0], data["x0"][0] - data["x"][0])  # R(0)^T (x_0j(0) - x(0))
    outward = FACE_SIGN[:, None] * np.eye(3)[FACE_AXIS]  # nbar_j
    half = 0.5 * np.asarray(OBJECT_SIZE)[FACE_AXIS]
    for j in range(3):  # on its face (just off it), under the tip centre at the grasp
        np.testing.assert_allclose(start[j] @ outward[j], half[j] + ROLL_LIFT, atol=1e-12)
        tangent = np.eye(3) - np.outer(outward[j], outward[j])
        np.testing.assert_allclose(tangent @ start[j], tangent @ c[j], atol=1e-12)
    # where the run's contact point was then (within the tip's deformation of the face)
    if "contact_point" in data:
        on_face = (data["contact_point"][0] - data["x"][0]) @ data["R"][0]
        assert np.all(np.linalg.norm(start - on_face, axis=1) < 2e-3)


def _replay_messages(html: str) -> list[dict]:
    """The messages of viser's recording embedded in a replay page."""
    data = base64.b64decode(re.search(r'__VISER_EMBED_DATA__="([^"]*)"', html).group(1))
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=int.from_bytes(data[:8], "little"))
    size = int.from_bytes(inner[:8], "little")
    return [m for _, m in msgspec.msgpack.decode(inner[8 : 8 + size])["messages"]]


def test_the_html_replay_has_the_estimate_and_the_arrows(run, kinematics):
    data = run.data
    frames = [{"mujoco": _snapshot(data, i)} for i in (0, 3000, 5999)]
    messages = _replay_messages(replay_html(frames, kinematics, (data["x_m"][0], data["r_virtual"][0])))
    named = lambda name: [m for m in messages if m.get("name") == name]  # noqa: E731
    poses = [m for m in named("/estimated_frame") if m.get("type") == "SetPositionMessage"]
    assert len(poses) >= 2, "the estimated frame does not move in the replay"
    np.testing.assert_allclose(poses[-1]["position"], data["x_est"][5999], atol=1e-9)
    assert any(m.get("type") == "SetSceneNodeVisibilityMessage" and m["visible"] for m in named("/estimated_frame"))
    shown = [m["visible"] for m in named("/object/roll") if m.get("type") == "SetSceneNodeVisibilityMessage"]
    assert shown and shown[-1], "no face arrows in the replay"


def free_ends_mm(x, R, x0, length: float, tip_radius: float) -> np.ndarray:
    """(N, 3) how much of each of the frames' x, y, z axes (`length` long from x, along R's columns),
    counted back from its end, lies outside the object's box and every fingertip sphere (centres x0,
    `tip_radius`) [mm]: 0 where the end itself is hidden."""
    steps = np.linspace(length, 0.0, 201)  # from the end back
    half = np.asarray(OBJECT_SIZE) / 2
    out = np.zeros((len(x), 3))
    for k in range(3):
        points = x[:, None] + steps[None, :, None] * R[:, None, :, k]  # (N, steps, 3)
        local = np.einsum("nsi,nik->nsk", points - x[:, None], R)
        inside = (np.abs(local) <= half).all(axis=2)
        inside |= (np.linalg.norm(points[:, :, None] - x0[:, None], axis=3) < tip_radius).any(axis=2)
        free = np.where(inside.any(axis=1), inside.argmax(axis=1), len(steps) - 1)  # steps until hidden
        out[:, k] = free * (steps[0] - steps[1]) * 1e3
    return out


@pytest.mark.parametrize("backend", ["mujoco", "paper"])
def test_the_true_axes_stand_out_of_the_object_and_the_tips(backend):
    """The true frame's red, green and blue axes (TRUE_AXES) end at least 5 mm clear of the object
    and of every fingertip drawn on the page (TIP_RADIUS, the red index tip on the face x points
    at, the green middle tip on y's) all through paper-steps; the estimate's axes reach past them."""
    from blindgrasp.sim.views import ESTIMATED_AXES, TIP_RADIUS, TRUE_AXES

    data = observed("paper-steps", backend).data
    rows = slice(0, None, 50)
    free = free_ends_mm(data["x"][rows], data["R"][rows], data["x0"][rows], TRUE_AXES[0], TIP_RADIUS)
    assert free.min() >= 5.0, f"{backend}: the least of the x, y, z axes' ends in the clear: {free.min(axis=0)} mm"
    assert ESTIMATED_AXES[0] > TRUE_AXES[0] and ESTIMATED_AXES[1] < TRUE_AXES[1]
