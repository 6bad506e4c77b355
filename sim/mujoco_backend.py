"""MuJoCo backend: the hand and the object in MuJoCo, driven by the blind controller.

The soft fingertip (9) (derivation: docs/derivations.md). MuJoCo's contact is a mass-normalised
spring: with impedance d, the direct solref (-K, -B) and A the diagonal MuJoCo uses for the
contact row in its regulariser R = (1 - d) A / d (efc_diagA), a contact at rest carries
f = aref / R = (K r + B v) / ((1 - d) A) (engine_core_constraint.c: k = K / d^2, b = B / d,
aref = -b v - k d r). With a constant impedance d = D_IMP and, at every physics step, for each
fingertip pair
    K = k_f r (1 - D_IMP) A,      B = b_f (1 - D_IMP) A,
    b_f = 1000 pi (2 r_j r - r^2) / (2 r_j)
the normal force at rest is f = k_f r^2 + b_f v, eq. (9), whatever the posture: the A in K and B
is the A in R. (MuJoCo's default diagonal is approximate and constant per pair, from
body_invweight0; it is read from MuJoCo all the same.) A small D_IMP keeps MuJoCo's response to
other forces close to that of a plain spring.
Tangentially the contact is frictional (condim 3, elliptic cone) with MuJoCo's noslip solver
enforcing no slip inside the cone; the cone comes from this same normal force.
The joint damping -C q_dot of (16) is realised as MuJoCo joint damping, which the implicitfast
integrator treats implicitly (the stiffest mode of the hand); the controller still reports it in u_s.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from numba import njit

from control.gains import Gains, Terms
from control.kinematics import FINGERS, NQ, TIP_GEOMS, TIP_SITES
from control.law import ControlOutput
from control.paths import HAND_XML
from sim.backend import GRAVITY, Backend, ModelError, SimulationDiverged, Snapshot
from sim.fingertip import K_F, elastic_energy, face_geometry, normal_damping

# Constant contact impedance (solimp dmin = dmax). Small keeps the normal response close to a
# plain spring's; below ~0.05 the soft friction of MuJoCo's main solve gives the noslip pass
# more than it can correct and the tips creep (measured: 10 mm/s at 0.02, < 1 um/s at 0.05-0.9).
D_IMP = 0.1


@njit(cache=True)
def contact_law_solref(dist, geom1, efc_address, diag_a, finger_of_geom, radii, pair_of_finger, pair_solref):
    """Write each fingertip pair's direct solref (-K, -B) in place (module docstring):
    K = k_f r (1 - D_IMP) A, B = b_f(r) (1 - D_IMP) A, r the penetration, A MuJoCo's efc_diagA."""
    for i in range(dist.shape[0]):
        j = finger_of_geom[geom1[i]]
        if j < 0 or efc_address[i] < 0:
            continue
        r = min(max(-dist[i], 0.0), radii[j])
        scale = (1.0 - D_IMP) * diag_a[efc_address[i]]
        pair_solref[pair_of_finger[j], 0] = -K_F * r * scale
        pair_solref[pair_of_finger[j], 1] = -normal_damping(r, radii[j]) * scale


@njit(cache=True)
def read_contacts(geom1, efc_address, efc_force, efc_vel, finger_of_geom, slip, dt):
    """Normal force and contact flag of each fingertip; adds slip speed * dt to slip in place.

    Elliptic cones: a contact's first constraint row is the normal, the next two the tangents."""
    f = np.zeros(3)
    active = np.zeros(3, dtype=np.bool_)
    for i in range(geom1.shape[0]):
        j = finger_of_geom[geom1[i]]
        row = efc_address[i]
        if j < 0 or row < 0:
            continue
        f[j] = efc_force[row]
        active[j] = True
        slip[j] += np.sqrt(efc_vel[row + 1] ** 2 + efc_vel[row + 2] ** 2) * dt
    return f, active


@njit(cache=True)
def deepest_tip(geom1, dist, finger_of_geom, radii):
    """(finger, depth) of the first fingertip whose penetration reaches its radius, else (-1, 0)."""
    for i in range(geom1.shape[0]):
        j = finger_of_geom[geom1[i]]
        if j >= 0 and -dist[i] >= radii[j]:
            return j, -dist[i]
    return -1, 0.0


_BAD_STATE_WARNINGS = (
    (mujoco.mjtWarning.mjWARN_BADQPOS, "position (NaN/Inf)"),
    (mujoco.mjtWarning.mjWARN_BADQVEL, "velocity (NaN/Inf)"),
    (mujoco.mjtWarning.mjWARN_BADQACC, "acceleration (unstable)"),
)


class MujocoBackend(Backend):
    """The hand + object of an MJCF (assets/hand.xml by default) in MuJoCo."""

    name = "mujoco"
    DEFAULT_DT = 2.5e-4  # s: the contact damping b_f A ~ 3.3e3 1/s is explicit: dt < 6e-4 s
    MAX_DT = 1e-3

    def __init__(self, mjcf: Path | str = HAND_XML, dt: float | None = None, control_every: int = 1,
                 gains: Gains | None = None, terms: Terms | None = None) -> None:  # fmt: skip
        super().__init__(mjcf, dt, control_every, gains, terms)
        try:
            self.model = mujoco.MjModel.from_xml_path(str(self.mjcf))
        except ValueError as exc:
            raise ModelError(f"{self.mjcf}: MuJoCo cannot load it: {exc}") from None
        self.model.opt.timestep = self.dt
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._tip_geoms = np.array([m.geom(g).id for g in TIP_GEOMS])
        self._tip_sites = np.array([m.site(s).id for s in TIP_SITES])
        self._pairs = np.array([m.pair(f"contact_{f}").id for f in FINGERS])
        self._obj_body = m.body("object").id
        self._obj_qpos = m.jnt_qposadr[m.body_jntadr[self._obj_body]]
        self._half_size = m.geom("object_geom").size.copy()
        self._finger_of_geom = np.full(m.ngeom, -1, dtype=np.int64)
        self._finger_of_geom[self._tip_geoms] = np.arange(3)
        for p in self._pairs:
            m.pair_solimp[p] = (D_IMP, D_IMP, 0.001, 0.5, 1.0)
        self.last_output: ControlOutput | None = None
        self._slip = np.zeros(3)
        self._slip_t = 0.0
        self.reset()

    # -- state -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, keyframe: str = "paper") -> None:
        try:
            key = self.model.key(keyframe).id
        except KeyError:
            raise ModelError(f"{self.mjcf}: no keyframe named {keyframe!r}") from None
        mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        self._apply_damping()
        mujoco.mj_forward(self.model, self.data)
        self._init_grasp_frame(self.data.qpos[:NQ].copy())
        self._steps = 0
        self._slip[:] = 0.0
        self._slip_t = 0.0
        self._update_contact_law()
        mujoco.mj_forward(self.model, self.data)
        self._control()

    def _settings_changed(self) -> None:
        self._apply_damping()
        super()._settings_changed()

    def set_gravity(self, on: bool) -> None:
        self.model.opt.gravity[:] = (0.0, 0.0, -GRAVITY) if on else (0.0, 0.0, 0.0)
        self.watchdog.rebase()

    @property
    def gravity_on(self) -> bool:
        return bool(self.model.opt.gravity[2] != 0.0)

    # The state: MuJoCo's mjSTATE_INTEGRATION (time, qpos, qvel, act, warm start, ctrl, applied
    # forces, ...), then what this backend itself rewrites each step or keeps: the contact law's
    # per-pair solref (3 x 2), the slip read-out (3 + its time) and the step count.
    _SPEC = mujoco.mjtState.mjSTATE_INTEGRATION

    @property
    def state_size(self) -> int:
        return mujoco.mj_stateSize(self.model, self._SPEC) + 6 + 3 + 1 + 1

    def get_state(self) -> np.ndarray:
        physics = np.empty(mujoco.mj_stateSize(self.model, self._SPEC))
        mujoco.mj_getState(self.model, self.data, physics, self._SPEC)
        return np.concatenate([physics, self.model.pair_solref[self._pairs].ravel(), self._slip,
                               [self._slip_t, self._steps]])  # fmt: skip

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=float)
        if state.shape != (self.state_size,):
            raise ValueError(f"a {self.name} state has {self.state_size} numbers, got shape {state.shape}")
        n = mujoco.mj_stateSize(self.model, self._SPEC)
        mujoco.mj_setState(self.model, self.data, state[:n], self._SPEC)
        self.model.pair_solref[self._pairs] = state[n : n + 6].reshape(3, 2)
        self._slip[:] = state[n + 6 : n + 9]
        self._slip_t, self._steps = float(state[n + 9]), int(state[n + 10])
        self._apply_damping()
        mujoco.mj_forward(self.model, self.data)  # the derived quantities a snapshot reads
        # The read-outs of the controller at this instant; the torque in force is the restored ctrl
        # (with control_every > 1 it was computed at an earlier step and is held).
        ctrl = self.data.ctrl.copy()
        self._control()
        self.data.ctrl[:] = ctrl
        self.watchdog.rebase()

    def _apply_damping(self) -> None:
        # -C q_dot is part of u_s, integrated implicitly by MuJoCo.
        self._damping = self.gains.damping(self.terms)
        self.model.dof_damping[:NQ] = self._damping

    # -- stepping ----------------------------------------------------------------------------
    def _control(self) -> None:
        d = self.data
        qd = d.qvel[:NQ]
        out = self.controller(d.qpos[:NQ], qd, self.gains, self.targets, self.terms)
        self.last_output = out
        # MuJoCo applies the damping part itself (dof_damping): send the rest.
        d.ctrl[:] = out.u + self._damping * qd

    def _update_contact_law(self) -> None:
        """Set each pair's direct solref from its penetration and efc_diagA (module docstring)."""
        d = self.data
        if d.ncon:
            con = d.contact
            contact_law_solref(con.dist, con.geom1, con.efc_address, d.efc_diagA, self._finger_of_geom,
                               self.radii, self._pairs, self.model.pair_solref)  # fmt: skip

    def step(self, n: int = 1) -> None:
        """n physics steps; the state is checked once at the end (SimulationDiverged)."""
        m, d = self.model, self.data
        every = self.control_every
        for _ in range(n):
            mujoco.mj_step(m, d)
            self._steps += 1
            self._update_contact_law()  # physics, not control: every step whatever the control rate
            if self._steps % every == 0:
                self._control()
        self._check()

    def _check(self) -> None:
        d = self.data
        # MuJoCo checks qpos, qvel and qacc itself and, on a NaN/Inf or a huge value, resets the
        # state and counts a warning: catch that, never hide it behind the reset.
        counts = d.warning.number
        for warning, what in _BAD_STATE_WARNINGS:
            if counts[warning]:
                raise SimulationDiverged(f"t = {d.time:.4f} s: MuJoCo found a bad {what} and reset")
        if d.ncon:
            j, depth = deepest_tip(d.contact.geom1, d.contact.dist, self._finger_of_geom, self.radii)
            if j >= 0:
                raise SimulationDiverged(
                    f"t = {d.time:.4f} s: the {FINGERS[j]} fingertip went through the object "
                    f"(Delta r = {depth * 1e3:.1f} mm >= r = {self.radii[j] * 1e3:.0f} mm)"
                )

    # -- observation ---------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        m, d = self.model, self.data
        out = self.last_output
        x = d.qpos[self._obj_qpos : self._obj_qpos + 3].copy()
        R = d.xmat[self._obj_body].reshape(3, 3).copy()
        x0 = d.site_xpos[self._tip_sites].copy()
        dr, normals, points = face_geometry(x0, x, R, self.radii, self._half_size)
        con = d.contact
        # Slip: MuJoCo's friction-row velocities, sampled at the snapshot rate.
        f, active = read_contacts(con.geom1, con.efc_address, d.efc_force, d.efc_vel, self._finger_of_geom,
                                  self._slip, d.time - self._slip_t)  # fmt: skip
        self._slip_t = d.time
        obj_vel = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, self._obj_body, obj_vel, 0)
        kinetic = 0.5 * d.qvel @ self._mass_times(d.qvel)
        elastic = elastic_energy(dr, bilateral=False)
        # Gravity's potential, so that the energy is still never rising with gravity on (zero off).
        gravity = -float(self.model.body_mass @ (d.xipos @ self.model.opt.gravity))
        potential = out.potential
        # The controller's outputs and the targets are fresh or read-only arrays: no copies needed.
        return Snapshot(
            t=float(d.time), q=d.qpos[:NQ].copy(), qd=d.qvel[:NQ].copy(), u=out.u,
            tip_forces=out.forces, x0=x0,
            x_m=out.x_m, r_virtual=out.r_virtual, x_d=self.targets.x_d, r_d=self.targets.r_d, x=x, R=R,
            v=obj_vel[3:], omega=obj_vel[:3], f=f, dr=dr, contact_point=points, contact_normal=normals,
            in_contact=active, slip=self._slip.copy(), energy=float(kinetic + elastic + potential + gravity),
            constraint_residual=None,
        )  # fmt: skip

    def _mass_times(self, v: np.ndarray) -> np.ndarray:
        out = np.zeros(self.model.nv)
        mujoco.mj_mulM(self.model, self.data, out, v)
        return out
