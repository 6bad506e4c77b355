"""assets/hand.xml against the paper's Table I and the reference geometry of docs/derivations.md."""

import mujoco
import numpy as np
import pytest

from blindgrasp.control.kinematics import FINGERS, TIP_GEOMS, TIP_SITES

LENGTHS = (0.050, 0.030, 0.020)  # m, links 1-3 of every finger
MASSES = (0.050, 0.030, 0.020)  # kg
# Table I inertias about each link's own axes, third entry about the long axis.
INERTIAS = ((1.04e-5, 1.04e-5, 0.06e-5), (2.25e-6, 2.25e-6, 0.38e-6), (0.67e-6, 0.67e-6, 0.25e-6))
LONG_AXIS = {"index": 0, "middle": 1, "thumb": 1}
# The fingertip centres with the `paper` keyframe (docs/derivations.md), to 0.1 mm.
TIPS_PAPER = {"index": (0.0272, 0.0250, 0.0890), "middle": (0.0000, 0.0422, 0.0909), "thumb": (0.0, 0.0052, 0.0847)}


def body_inertia_tensor(model: mujoco.MjModel, body: int) -> np.ndarray:
    """The inertia tensor about the body's centre of mass, in the body frame."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.body_iquat[body])
    rot = rot.reshape(3, 3)
    return rot @ np.diag(model.body_inertia[body]) @ rot.T


@pytest.mark.parametrize("finger", FINGERS)
def test_links_match_table1(mj_model, finger):
    axis = LONG_AXIS[finger]
    for k in range(3):
        body = mj_model.body(f"{finger}_link{k + 1}").id
        assert mj_model.body_mass[body] == pytest.approx(MASSES[k], rel=1e-12)
        # Uniform rod: centre of mass at mid-link, along the long axis.
        expected_com = np.zeros(3)
        expected_com[axis] = LENGTHS[k] / 2
        np.testing.assert_allclose(mj_model.body_ipos[body], expected_com, atol=1e-12)
        expected = np.full(3, INERTIAS[k][0])
        expected[axis] = INERTIAS[k][2]
        np.testing.assert_allclose(body_inertia_tensor(mj_model, body), np.diag(expected), rtol=1e-9, atol=1e-15)
        # Link length: the next body (or the tip site) sits LENGTHS[k] along the long axis.
        if k < 2:
            offset = mj_model.body_pos[mj_model.body(f"{finger}_link{k + 2}").id]
        else:
            offset = mj_model.site_pos[mj_model.site(f"tip_{finger}").id]
        np.testing.assert_allclose(np.abs(offset), np.eye(3)[axis] * LENGTHS[k], atol=1e-12)


def test_base_joints_carry_no_link(mj_model):
    for name in ("index_base", "middle_base", "thumb_base", "thumb_roll"):
        assert mj_model.body_mass[mj_model.body(name).id] <= 1e-6


def test_tips_object_and_options(mj_model):
    for geom, site in zip(TIP_GEOMS, TIP_SITES, strict=True):
        g = mj_model.geom(geom)
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert g.size[0] == pytest.approx(0.010)
        np.testing.assert_allclose(g.pos, mj_model.site(site).pos, atol=1e-12)  # sphere centred at the tip
    obj = mj_model.body("object").id
    assert mj_model.body_mass[obj] == pytest.approx(0.05)
    np.testing.assert_allclose(body_inertia_tensor(mj_model, obj), np.diag([0.68e-5, 1.02e-5, 0.68e-5]), rtol=1e-9)
    np.testing.assert_allclose(mj_model.geom("object_geom").size, [0.0175, 0.010, 0.0175], atol=1e-12)
    assert mj_model.jnt_type[mj_model.body_jntadr[obj]] == mujoco.mjtJoint.mjJNT_FREE
    np.testing.assert_allclose(mj_model.opt.gravity, 0.0)  # the paper's model has no gravity
    assert mj_model.nu == 13 and mj_model.nq == 13 + 7
    # Bases and joint axes of docs/derivations.md (at q = 0).
    axes = {
        "index": [(1, 0, 0), (0, 1, 0), (0, 1, 0), (0, 1, 0)],
        "middle": [(0, 1, 0)] + [(1, 0, 0)] * 3,
        "thumb": [(0, 0, 1), (0, 1, 0)] + [(1, 0, 0)] * 3,
    }
    for finger, finger_axes in axes.items():
        for k, axis in enumerate(finger_axes):
            np.testing.assert_allclose(mj_model.joint(f"{finger}_j{k + 1}").axis, axis)
    bases = {"index": (0, 0.025, 0), "middle": (0, 0.035, 0), "thumb": (0, 0, 0)}
    for finger, base in bases.items():
        np.testing.assert_allclose(mj_model.body(f"{finger}_base").pos, base)


def test_paper_keyframe_puts_tips_on_their_faces(mj_model):
    data = mujoco.MjData(mj_model)
    mujoco.mj_resetDataKeyframe(mj_model, data, mj_model.key("paper").id)
    mujoco.mj_forward(mj_model, data)
    for finger in FINGERS:
        np.testing.assert_allclose(data.site(f"tip_{finger}").xpos, TIPS_PAPER[finger], atol=1e-4)
    np.testing.assert_allclose(data.body("object").xpos, (0.005, 0.025, 0.085), atol=1e-12)
    # Deformations of (8): index on +X, middle on +Y, thumb on -Y.
    x = data.body("object").xpos
    tip = {f: data.site(f"tip_{f}").xpos for f in FINGERS}
    dr = [0.0275 - (tip["index"][0] - x[0]), 0.020 - (tip["middle"][1] - x[1]), 0.020 - (x[1] - tip["thumb"][1])]
    np.testing.assert_allclose(dr, [5.2e-3, 2.8e-3, 0.2e-3], atol=0.1e-3)


def test_a_non_default_mjcf_is_honoured(tmp_path):
    """Both backends (and the controller inside them) read the MJCF they are given: here a hand
    with 12 mm fingertips holding a 0.08 kg object."""
    from blindgrasp.control.paths import HAND_XML
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.backends.paper import PaperBackend

    text = HAND_XML.read_text()
    text = text.replace('<geom type="sphere" size="0.010"', '<geom type="sphere" size="0.012"')
    text = text.replace('<inertial pos="0 0 0" mass="0.05"', '<inertial pos="0 0 0" mass="0.08"')
    path = tmp_path / "big_tips.xml"
    path.write_text(text)
    for cls in (MujocoBackend, PaperBackend):
        backend = cls(mjcf=path)
        np.testing.assert_allclose(backend.controller.radii, 0.012)
        np.testing.assert_allclose(backend.radii, 0.012)
        snap = backend.snapshot()
        assert snap.dr[0] == pytest.approx(5.2e-3 + 2e-3, abs=0.1e-3)  # 2 mm deeper with a 2 mm larger tip
        backend.step(round(0.05 / backend.dt))
        assert np.all(backend.snapshot().f > 0)
    assert PaperBackend(mjcf=path).mass == pytest.approx(0.08)
    mj = MujocoBackend(mjcf=path)
    assert mj.model.body_mass[mj.model.body("object").id] == pytest.approx(0.08)


def test_missing_keyframe_is_a_model_error():
    from blindgrasp.sim.backends.checks import ModelError
    from blindgrasp.sim.backends.mujoco import MujocoBackend
    from blindgrasp.sim.backends.paper import PaperBackend

    for cls in (MujocoBackend, PaperBackend):
        with pytest.raises(ModelError, match="no keyframe named 'nope'"):
            cls().reset("nope")
