"""The control law against the potentials it descends, by central finite differences in q.

u_s + C q_dot = -dP_s/dq, u_x = -dP_x/dq (K_vx = 0), u_r = -d(P_X + P_Y)/dq: each pins every
factor of its term (kappa_j, sum r, the signs, the virtual-frame Jacobians).
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from blindgrasp.control import DegenerateGraspError, Gains, Targets, Terms
from blindgrasp.control.kinematics import HandChain
from blindgrasp.control.law import (
    attitude_force,
    attitude_potential,
    controller_potential,
    grasp_potential,
    position_potential,
)
from blindgrasp.control.rotations import rotation_about
from blindgrasp.control.virtual_frame import frame_jacobians, virtual_frame, virtual_position
from tests.conftest import Q_PAPER, random_grasp_q
from tests.finite_differences import gradient


def random_targets(rng, x0):
    vf = virtual_frame(x0)
    x_d = x0.mean(axis=0) + rng.normal(scale=0.005, size=3)
    return Targets(x_d, rotation_about(rng.normal(size=3), rng.uniform(-20, 20)) @ vf.r)


def random_gains(rng):
    return Gains(
        f_d=rng.uniform(0.5, 2.0), K_px=rng.uniform(100, 400, 3), K_X=rng.uniform(1, 4, 3), K_Y=rng.uniform(1, 4, 3)
    )


@pytest.fixture
def cases(kinematics, rng):
    out = []
    for _ in range(8):
        q = random_grasp_q(rng)
        out.append((q, rng.normal(size=13), random_gains(rng), random_targets(rng, kinematics.tips(q).x0)))
    return out


def test_grasp_term_is_gradient_plus_damping(controller, kinematics, cases):
    for q, qd, gains, targets in cases:
        out = controller(q, qd, gains, targets, Terms(u_s=True, u_x=False, u_r=False))

        def p_s(qq):
            x0 = kinematics.tips(qq).x0
            return grasp_potential(x0, virtual_position(x0), gains.f_d, kinematics.radii)

        grad = gradient(p_s, q)
        np.testing.assert_allclose(out.u_s + gains.joint_damping * qd, -grad, atol=1e-7)
        np.testing.assert_allclose(out.u, out.u_s)
        assert np.all(out.u_x == 0) and np.all(out.u_r == 0)


def test_position_term_is_gradient(controller, kinematics, cases):
    for q, _, gains, targets in cases:
        out = controller(q, np.zeros(13), gains, targets, Terms(u_s=False, u_x=True, u_r=False))
        grad = gradient(
            lambda qq: position_potential(virtual_position(kinematics.tips(qq).x0), targets.x_d, gains.K_px, gains.f_d),
            q,
        )
        np.testing.assert_allclose(out.u_x, -grad, atol=1e-7)
        # kappa_j = f_d / 9 for equal radii: the tip forces are -f_d/9 K_px (x_M - x_d).
        expected = -gains.f_d / 9 * gains.K_px * (out.x_m - targets.x_d)
        np.testing.assert_allclose(out.forces[1], np.tile(expected, (3, 1)), rtol=1e-12)


def test_position_damping_removes_energy(controller, cases):
    """With K_vx > 0, u_x . q_dot gains a -K_vx |x_M_dot|^2 kappa-weighted part (sign of (18))."""
    for q, qd, gains, targets in cases:
        damped = gains.replace(K_vx=np.full(3, 5.0))
        targets = Targets(controller(q, qd, gains, targets).x_m, targets.r_d)  # x_M = x_d: only damping left
        out = controller(q, qd, damped, targets, Terms(u_s=False, u_x=True, u_r=False))
        power = out.u_x @ qd
        assert power == pytest.approx(-3 * damped.f_d / 9 * 5.0 * (out.x_m_dot @ out.x_m_dot), rel=1e-9)


def test_attitude_term_is_gradient(controller, kinematics, cases):
    for q, _, gains, targets in cases:
        out = controller(q, np.zeros(13), gains, targets, Terms(u_s=False, u_x=False, u_r=True))
        grad = gradient(
            lambda qq: attitude_potential(virtual_frame(kinematics.tips(qq).x0).r, targets.r_d, gains.K_X, gains.K_Y), q
        )
        np.testing.assert_allclose(out.u_r, -grad, atol=1e-6 * max(1.0, np.abs(grad).max()))


def test_attitude_force_equals_jacobian_form(kinematics, cases):
    for q, _, gains, targets in cases:
        vf = virtual_frame(kinematics.tips(q).x0)
        j_rx, j_ry, _ = frame_jacobians(vf)
        dx, dy = vf.r[:, 0] - targets.r_d[:, 0], vf.r[:, 1] - targets.r_d[:, 1]
        expected = [-(j_rx[j].T @ (gains.K_X * dx) + j_ry[j].T @ (gains.K_Y * dy)) for j in range(3)]
        f = attitude_force(vf.r, vf.a, vf.b, vf.norm_a, vf.norm_c, targets.r_d, gains.K_X, gains.K_Y)
        np.testing.assert_allclose(f, expected, atol=1e-12 * max(1.0, np.abs(expected).max()))
        np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-10)  # internal forces: no net push


def test_total_torque_descends_the_total_potential(controller, kinematics, cases):
    """(27) with every term on: u = -d(P_s + P_x + P_X + P_Y)/dq - C q_dot, checked as a whole."""
    for q, qd, gains, targets in cases:
        out = controller(q, qd, gains, targets)
        grad = gradient(lambda qq: controller_potential(kinematics.tips(qq).x0, gains, targets, kinematics.radii), q)
        np.testing.assert_allclose(out.u, -grad - gains.joint_damping * qd, atol=1e-6 * max(1.0, np.abs(grad).max()))
        off = controller(q, qd, gains, targets, Terms(False, False, False))
        assert np.all(off.u == 0) and off.potential == 0.0


def test_controller_is_zero_at_rest_on_target_without_squeeze(controller, kinematics):
    x0 = kinematics.tips(Q_PAPER).x0
    vf = virtual_frame(x0)
    out = controller(Q_PAPER, np.zeros(13), Gains(), Targets(x0.mean(0), vf.r), Terms(u_s=False))
    np.testing.assert_allclose(out.u, 0.0, atol=1e-15)


def test_grasp_squeeze_at_paper_posture(controller, kinematics):
    """At the paper posture the squeeze points each tip at x_M with f_d |x_0j - x_M| / sum r."""
    x0 = kinematics.tips(Q_PAPER).x0
    out = controller(Q_PAPER, np.zeros(13), Gains(), Targets(x0.mean(0), virtual_frame(x0).r))
    f_s = out.forces[0]
    np.testing.assert_allclose(f_s, -(x0 - x0.mean(0)) / 0.03, rtol=1e-12)


class _CollinearHand:
    """A hand whose tips lie on one line at q = 0 (a stand-in: no real posture of ours is exactly so)."""

    radii = np.full(3, 0.01)
    chain = HandChain(
        parent=np.full(13, -1),
        placement_rot=np.tile(np.eye(3), (13, 1, 1)),
        placement_pos=np.zeros((13, 3)),
        axis=np.tile([0.0, 0.0, 1.0], (13, 1)),
        tip_joint=np.array([0, 4, 8]),
        tip_pos=np.array([[0.0, 0.0, 0.1], [0.0, 0.02, 0.1], [0.0, 0.01, 0.1]]),
        mass=np.zeros(13),
        lever=np.zeros((13, 3)),
        inertia=np.zeros((13, 3, 3)),
    )


@pytest.mark.parametrize("terms", [Terms(), Terms(u_r=False)])
def test_collinear_tips_give_an_error_not_nan(terms):
    from blindgrasp.control import BlindController

    with pytest.raises(DegenerateGraspError, match="collinear"):
        BlindController(_CollinearHand())(np.zeros(13), np.zeros(13), Gains(), Targets(np.zeros(3), np.eye(3)), terms)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, 13, elements=st.floats(-0.4, 0.4)), arrays(np.float64, 13, elements=st.floats(-50, 50)))
def test_torques_finite_for_any_grasp(controller, dq, qd):
    out = controller(Q_PAPER + dq, qd, Gains(), Targets(np.zeros(3) + 0.02, np.eye(3)))
    assert np.all(np.isfinite(out.u))


def test_gains_are_validated():
    from blindgrasp.control.errors import ConfigError

    with pytest.raises(ConfigError, match="f_d"):
        Gains(f_d=0.0)
    with pytest.raises(ConfigError, match="C_t"):
        Gains(C_t=np.zeros(5))
    with pytest.raises(ConfigError, match="K_px"):
        Gains(K_px=[np.nan, 1, 1])
    with pytest.raises(ConfigError, match="R~_d"):
        Targets(np.zeros(3), np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ConfigError, match="x_d"):
        Targets([0, 0, np.inf], np.eye(3))


def test_table1_defaults():
    g = Gains()
    assert g.f_d == 1.0
    np.testing.assert_array_equal(g.K_px, [250, 250, 300])
    np.testing.assert_array_equal(g.K_vx, 0)
    np.testing.assert_array_equal(g.K_X, 2.5)
    np.testing.assert_array_equal(g.K_Y, 2.5)
    np.testing.assert_allclose(g.C_i, [0.015, 0.015, 0.010, 0.008])
    np.testing.assert_allclose(g.C_m, [0.015, 0.015, 0.010, 0.008])
    np.testing.assert_allclose(g.C_t, [0.018, 0.015, 0.015, 0.010, 0.008])


def test_relative_targets(kinematics):
    x0 = kinematics.tips(Q_PAPER).x0
    r0 = virtual_frame(x0).r
    t = Targets.relative(x0.mean(0), r0, offset=(0, 0.003, 0.003), axis=(0, 0, 1), deg=1.0)
    np.testing.assert_allclose(t.x_d, x0.mean(0) + [0, 0.003, 0.003])
    np.testing.assert_allclose(t.r_d, rotation_about((0, 0, 1), 1.0) @ r0)
    assert np.degrees(np.arccos((np.trace(t.r_d @ r0.T) - 1) / 2)) == pytest.approx(1.0)


def test_reported_potential_is_the_papers(controller, kinematics, cases):
    """The potential the controller reports (the energy's share the backends add), against the
    paper's formulas typed out here with numpy: P_s (16), kappa-weighted P_x (18), P_X + P_Y (22)-(23)."""
    for q, qd, gains, targets in cases:
        x0 = kinematics.tips(q).x0
        x_m = x0.mean(axis=0)
        r = virtual_frame(x0).r
        e = x_m - targets.x_d
        parts = {
            "u_s": gains.f_d / (2 * 0.03) * np.sum((x0 - x_m) ** 2),
            "u_x": 3 * (0.01 * gains.f_d / (3 * 0.03)) * 0.5 * e @ np.diag(gains.K_px) @ e,
            "u_r": 0.5 * (r[:, 0] - targets.r_d[:, 0]) @ np.diag(gains.K_X) @ (r[:, 0] - targets.r_d[:, 0])
            + 0.5 * (r[:, 1] - targets.r_d[:, 1]) @ np.diag(gains.K_Y) @ (r[:, 1] - targets.r_d[:, 1]),
        }
        for terms in (Terms(), Terms(u_s=False), Terms(u_x=False), Terms(u_r=False)):
            out = controller(q, qd, gains, targets, terms)
            expected = sum(v for k, v in parts.items() if getattr(terms, k))
            assert out.potential == pytest.approx(expected, rel=1e-12, abs=1e-18)


def test_packed_gains_and_targets_round_trip(rng):
    """The app's history stores gains and targets packed (pack_gains / pack_targets); unpacking
    gives them back exactly, every field (the layout has one home: control/law.py)."""
    from blindgrasp.control.law import pack_gains, pack_targets, unpack_gains, unpack_targets

    gains = Gains().replace(
        f_d=1.3,
        K_px=[200.0, 210.0, 220.0],
        K_vx=[0.1, 0.2, 0.3],
        K_X=[1.0, 2.0, 3.0],
        K_Y=[2.0, 2.5, 3.0],
        C_i=[0.01, 0.02, 0.03, 0.04],
        C_m=[0.02, 0.02, 0.02, 0.02],
        C_t=[0.03, 0.03, 0.03, 0.03, 0.03],
    )
    back = unpack_gains(pack_gains(gains))
    for name in ("f_d", "K_px", "K_vx", "K_X", "K_Y", "C_i", "C_m", "C_t"):
        np.testing.assert_array_equal(getattr(back, name), getattr(gains, name), err_msg=name)
    targets = Targets(rng.normal(size=3), np.linalg.qr(rng.normal(size=(3, 3)))[0])
    again = unpack_targets(pack_targets(targets))
    np.testing.assert_array_equal(again.x_d, targets.x_d)
    np.testing.assert_array_equal(again.r_d, targets.r_d)
