"""The explanation from the truth (sim/explain.py) and what a run writes of it."""

import json

import numpy as np

from blindgrasp.sim.backends.fingertip import FACE_AXIS, FACE_SIGN, TANGENTS
from blindgrasp.sim.explain import object_frame_tips, shares
from blindgrasp.sim.mismatch import mismatch_angle_deg
from blindgrasp.sim.output.explain_figure import EXPLAINED_PNG
from blindgrasp.sim.output.files import write_outputs
from blindgrasp.sim.run import SUMMARY_KEYS
from tests.observed_runs import observed


def test_the_shares_and_together_add_up_to_the_mismatch_angle():
    data = observed("paper-steps", "mujoco").data
    part = {k: v[::250] for k, v in data.items()}  # every 0.25 s
    split = shares(part)
    world = mismatch_angle_deg(part["R"], part["R"][0], part["r_virtual"], part["r_virtual"][0])
    np.testing.assert_allclose(split["angle"], world, atol=1e-6)  # the object-frame angle is the summary's
    np.testing.assert_allclose(split["share"].sum(axis=1) + split["together"], world, atol=1e-6)
    assert abs(split["together"][-1]) < 0.5 * world[-1]  # the single-finger shares carry most of it
    assert np.all(np.abs(split["share"][-1]) < world[-1] + 1.0)


def test_the_tips_move_by_their_roll_along_the_face_and_their_squeeze_along_the_normal():
    """c_j(t) = c_j(0) + roll_j (face tangents) - (Delta r_j(t) - Delta r_j(0)) nbar_j, with Delta r the
    recorded deformation (8)."""
    data = observed("paper-steps", "mujoco").data
    c = object_frame_tips(data)
    rebuilt = np.repeat(c[:1], len(c), axis=0)
    for j in range(3):
        rebuilt[:, j, TANGENTS[j]] += data["roll"][:, j]
        rebuilt[:, j, FACE_AXIS[j]] -= FACE_SIGN[j] * (data["dr"][:, j] - data["dr"][0, j])
    np.testing.assert_allclose(rebuilt, c, atol=1e-12)
    s = observed("paper-steps", "mujoco").summary
    np.testing.assert_allclose(s["roll_m"], np.linalg.norm(data["roll"][-1], axis=1))
    assert min(s["roll_m"]) > 1e-3  # every contact point has moved millimetres over its face


def test_a_push_shows_the_slip_the_rolling_rows_cannot_see():
    """The rows alone (not told of the forces observer's slip flags: tests/test_force_observer.py
    has the observer that is) take the slide for rolling."""
    mujoco, paper = observed("hard-tap", "mujoco", slip_aware=False), observed("hard-tap", "paper")
    t, slip = mujoco.data["t"], mujoco.data["slip"]
    before = slip[np.searchsorted(t, 0.5)]  # the tap starts at 0.5 s
    assert mujoco.summary["slip_m"] == slip[-1].tolist()
    assert max(mujoco.summary["slip_m"]) - before.max() > 1e-3  # a millimetre slides during the tap
    assert mujoco.summary["observer_angle_error_deg"] > 5.0  # which the rows cannot see
    assert paper.summary["slip_m"] == [0.0, 0.0, 0.0]  # the paper's model cannot slip
    assert paper.summary["observer_angle_error_deg"] < 0.1


def test_a_run_writes_the_estimate_the_roll_the_slip_and_the_figure(tmp_path):
    result = observed("hard-tap", "paper")
    write_outputs(result, tmp_path)
    npz = np.load(tmp_path / "trajectory.npz")
    n = len(npz["t"])
    shapes = {k: npz[k].shape for k in ("x_est", "R_est", "roll", "slip")}
    assert shapes == {"x_est": (n, 3), "R_est": (n, 3, 3), "roll": (n, 3, 2), "slip": (n, 3)}
    header = (tmp_path / "trajectory.csv").read_text().split("\n", 1)[0].split(",")
    assert {"x_est_2", "R_est_22", "roll_00", "roll_21", "slip_2"} <= set(header)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert tuple(summary) == SUMMARY_KEYS
    assert len(summary["roll_m"]) == len(summary["slip_m"]) == 3
    assert summary["object_angle_error_deg"] > 0.0 and summary["object_position_error_m"] > 0.0
    assert (tmp_path / EXPLAINED_PNG).stat().st_size > 10_000
