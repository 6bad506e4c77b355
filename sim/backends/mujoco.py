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
The joint damping -C q_dot of (16) is realised as MuJoCo joint damping, which the Euler integrator
treats implicitly (the stiffest mode of the hand); the controller still reports it in u_s.
"""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np

from blindgrasp.control.force_observer import STATE_SIZE as FELT_SIZE
from blindgrasp.control.gains import Gains, Terms
from blindgrasp.control.kinematics import FINGERS, NQ, TIP_GEOMS
from blindgrasp.control.law import ControlOutput
from blindgrasp.control.observer import STATE_SIZE as OBSERVER_SIZE
from blindgrasp.control.paths import HAND_XML
from blindgrasp.control.rotations import quat_to_matrix
from blindgrasp.control.steer import COMMAND_SIZE
from blindgrasp.control.virtual_frame import check_tips
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.backends.checks import ModelError, raise_for_status
from blindgrasp.sim.backends.kernel_args import (
    Contacts,
    Mujoco,
    MujocoGroups,
    Physics,
    new_sample_work,
)
from blindgrasp.sim.backends.mujoco_kernels import (
    D_IMP,
    contact_law,
    control,
    mj_advance,
    mj_record,
    mj_sample,
    raw_steps,
)
from blindgrasp.sim.backends.mujoco_native import mj_step_address, native_view
from blindgrasp.sim.backends.snapshot import ROW_WIDTH
from blindgrasp.sim.gravity import gravity_of


class MujocoBackend(Backend):
    """The hand + object of an MJCF (assets/hand.xml by default) in MuJoCo, stepped by the
    compiled pipeline of sim/backends/mujoco_kernels.py."""

    name = "mujoco"
    DEFAULT_DT = 2.5e-4  # s: the contact damping b_f A ~ 3.3e3 1/s is explicit: dt < 6e-4 s
    MAX_DT = 1e-3

    def __init__(
        self,
        mjcf: Path | str = HAND_XML,
        dt: float | None = None,
        control_every: int = 1,
        gains: Gains | None = None,
        terms: Terms | None = None,
    ) -> None:
        super().__init__(mjcf, dt, control_every, gains, terms)
        try:
            self.model = mujoco.MjModel.from_xml_path(str(self.mjcf))
        except ValueError as exc:
            raise ModelError(f"{self.mjcf}: MuJoCo cannot load it: {exc}") from None
        self.model.opt.timestep = self.dt
        self.data = mujoco.MjData(self.model)
        m = self.model
        if m.opt.enableflags & mujoco.mjtEnableBit.mjENBL_DIAGEXACT:
            raise ModelError(f"{self.mjcf}: the fingertip law assumes MuJoCo's approximate efc_diagA (no diagexact)")
        self._tip_geoms = np.array([m.geom(g).id for g in TIP_GEOMS])
        self._pairs = np.array([m.pair(f"contact_{f}").id for f in FINGERS])
        self._obj_body = m.body("object").id
        self._obj_qpos = int(m.jnt_qposadr[m.body_jntadr[self._obj_body]])
        self._obj_dof = int(m.jnt_dofadr[m.body_jntadr[self._obj_body]])
        self._half_size = m.geom("object_geom").size.copy()
        self._obj_mass = float(m.body_mass[self._obj_body])
        self._obj_inertia = m.body_inertia[self._obj_body].copy()
        self._finger_of_geom = np.full(m.ngeom, -1, dtype=np.int64)
        self._finger_of_geom[self._tip_geoms] = np.arange(3)
        for p in self._pairs:
            m.pair_solimp[p] = (D_IMP, D_IMP, 0.001, 0.5, 1.0)
        self._chain = self.controller.kinematics.chain  # the hand as the controller knows it
        self._steps_buf = np.zeros(1, dtype=np.int64)
        self._slip = np.zeros(3)
        self._slip_t = np.zeros(1)
        self._init_observer(self._half_size, self._obj_inertia)
        # The kernels' arguments (sim/backends/kernel_args.py; the backend's own: MuJoCo's pointers
        # and offsets are made at the first reset).
        self._contacts = Contacts(self._finger_of_geom, self._pairs, m.pair_solref, self._slip, self._slip_t)
        self._physics = Physics(
            self.radii, self._half_size, self._obj_mass, self._obj_inertia, m.opt.gravity, new_sample_work(NQ)
        )
        self._native = None
        self._mj: Mujoco | None = None
        self._step_fn = mj_step_address()
        self.reset()
        # Compile every kernel now (zero steps), not in the middle of the first run or of the app.
        mj_advance(
            0,
            self.control_every,
            self._mj,
            self._contacts,
            self._chain,
            self._law(),
            self._out,
            self._physics,
            self._push,
            self._observing,
        )
        self.record(0, 1)

    # -- state -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def steps(self) -> int:
        return int(self._steps_buf[0])

    def reset(self, keyframe: str = "paper") -> None:
        try:
            key = self.model.key(keyframe).id
        except KeyError:
            raise ModelError(f"{self.mjcf}: no keyframe named {keyframe!r}") from None
        mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        self.push[:] = 0.0
        self._apply_damping()
        mujoco.mj_forward(self.model, self.data)
        if self._native is None:  # the layout check wants contacts: the keyframe has them
            self._native = native_view(self.model, self.data).offsets
            d = self.data
            self._mj = Mujoco(
                self._step_fn,
                self.model._address,
                d._address,
                self._native,
                d.qpos,
                d.qvel,
                d.ctrl,
                d.xfrc_applied,
                self._obj_body,
                self._obj_qpos,
                self._obj_dof,
                self._steps_buf,
            )
        self._init_grasp_frame(self.data.qpos[:NQ].copy())
        self._steps_buf[0] = 0
        self._slip[:] = 0.0
        self._slip_t[0] = 0.0
        contact_law(self._mj, self._contacts, self._physics)
        mujoco.mj_forward(self.model, self.data)
        d, at = self.data, self._obj_qpos
        self._start_observer(d.qpos[:NQ], d.qvel[:NQ], d.qpos[at : at + 3], quat_to_matrix(d.qpos[at + 3 : at + 7]))
        self._control()

    def _settings_changed(self) -> None:
        self._apply_damping()
        super()._settings_changed()

    @property
    def object_mass(self) -> float:
        return self._obj_mass

    def _joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos[:NQ].copy(), self.data.qvel[:NQ].copy()

    def set_gravity(self, gravity) -> None:
        self.model.opt.gravity[:] = gravity_of(gravity)
        self._settings_changed()  # u_g, when on, depends on it

    @property
    def gravity_vector(self) -> np.ndarray:
        return self.model.opt.gravity.copy()

    # The state: MuJoCo's mjSTATE_INTEGRATION (time, qpos, qvel, act, warm start, ctrl, applied
    # forces, ...), then what this backend itself rewrites each step or keeps: the contact law's
    # per-pair solref (3 x 2), the slip read-out (3 + its time), the step count, the blind
    # observer's state (control/observer.py), the targets the law is given when it steers the
    # object (control/steer.py) and the forces observer's state (control/force_observer.py).
    _SPEC = mujoco.mjtState.mjSTATE_INTEGRATION

    @functools.cached_property
    def _layout(self) -> dict[str, slice]:
        """The parts of the state vector, in order (MuJoCo's size is asked once: the app saves a
        state every 10 ms of simulated time)."""
        sizes = {
            "physics": mujoco.mj_stateSize(self.model, self._SPEC),
            "solref": 6,
            "slip": 3,
            "slip_t": 1,
            "steps": 1,
            "observer": OBSERVER_SIZE,
            "command": COMMAND_SIZE,
            "felt": FELT_SIZE,
        }
        ends = np.cumsum(list(sizes.values()))
        return {name: slice(int(end - size), int(end)) for (name, size), end in zip(sizes.items(), ends, strict=True)}

    @property
    def state_size(self) -> int:
        return self._layout["felt"].stop

    def get_state(self) -> np.ndarray:
        part = self._layout
        state = np.empty(self.state_size)
        mujoco.mj_getState(self.model, self.data, state[part["physics"]], self._SPEC)
        state[part["solref"]] = self.model.pair_solref[self._pairs].ravel()
        state[part["slip"]] = self._slip
        state[part["slip_t"]] = self._slip_t[0]
        state[part["steps"]] = self.steps
        state[part["observer"]] = self._observer
        state[part["command"]] = self._command
        state[part["felt"]] = self._felt
        return state

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=float)
        if state.shape != (self.state_size,):
            raise ValueError(f"a {self.name} state has {self.state_size} numbers, got shape {state.shape}")
        part = self._layout
        mujoco.mj_setState(self.model, self.data, state[part["physics"]], self._SPEC)
        self.model.pair_solref[self._pairs] = state[part["solref"]].reshape(3, 2)
        self._slip[:] = state[part["slip"]]
        self._slip_t[0], self._steps_buf[0] = float(state[part["slip_t"]][0]), int(state[part["steps"]][0])
        self._observer[:] = state[part["observer"]]
        self._command[:] = state[part["command"]]
        self._felt[:] = state[part["felt"]]
        self.push[:] = self.data.xfrc_applied[self._obj_body]  # the wrench of the step that led here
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
        control(self._mj, self._chain, self._law(), self._law_targets(), self._out, self._squeeze())
        if self._out.scalars[1] < 0.5:
            check_tips(self.controller.kinematics.tips(d.qpos[:NQ]).x0)  # DegenerateGraspError, with the reason

    def kernel_groups(self) -> MujocoGroups:
        """The kernels' arguments at the present settings, by name (the bench times the kernels with them)."""
        return MujocoGroups(
            self._mj, self._contacts, self._chain, self._law(), self._out, self._physics, self._push, self._observing
        )

    def raw_steps(self, n: int) -> None:
        """n bare mj_steps in one compiled call: no contact law, no controller, no checks (the
        bench's measure of MuJoCo's own share of a step)."""
        raw_steps(n, self._step_fn, self.model._address, self.data._address)
        self._steps_buf[0] += n

    def step(self, n: int = 1) -> None:
        """n physics steps in one compiled call (sim/backends/mujoco_kernels.py); the state is checked at
        the end (SimulationDiverged)."""
        status = self._call(
            mj_advance,
            n,
            self.control_every,
            self._mj,
            self._contacts,
            self._chain,
            self._law(),
            self._out,
            self._physics,
            self._push,
            self._observing,
        )
        self._raise_for(status)

    def _record_into(self, rows: np.ndarray, per_sample: int) -> tuple[int, int]:
        return self._call(
            mj_record,
            per_sample,
            self.control_every,
            rows,
            self._mj,
            self._contacts,
            self._chain,
            self._law(),
            self._out,
            self._physics,
            self._push,
            self._observing,
        )

    def sample_row(self) -> np.ndarray:
        row = np.empty(ROW_WIDTH)
        self._call(
            mj_sample,
            row,
            self._mj,
            self._contacts,
            self._chain,
            self._law(),
            self._out,
            self._physics,
            self._push,
            self._observing,
        )
        return row

    def _raise_for(self, status: int) -> None:
        d = self.data

        def depth(j: int) -> float:
            return float(max(-d.contact.dist[d.contact.geom1 == self._tip_geoms[j]], default=0.0))

        raise_for_status(status, d.time, depth, self.radii)

    @property
    def last_output(self) -> ControlOutput:
        """The controller's outputs at its last evaluation (copies)."""
        torques, forces, frame, scalars = self._out[:4]
        return ControlOutput(
            torques[0].copy(),
            torques[1].copy(),
            torques[2].copy(),
            torques[3].copy(),
            frame[0].copy(),
            frame[1].copy(),
            frame[2:5].copy(),
            self.controller.kinematics.tips(self.data.qpos[:NQ]).x0,
            forces.copy(),
            float(scalars[0]),
        )
