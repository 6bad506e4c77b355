"""The paper's own dynamics (Tahara et al. 2010, Sec. II, eqs. 1-15) as a second backend.

Generalised velocity v = (q_dot (13), x_dot (3), omega (3, object frame)). Per step of dt:
  fingers (11)-(13):  H q_ddot + (1/2 H_dot + S) q_dot = u + sum_j J_0j^T n_j f_j + torsion + A_q^T lambda
                      (H from Pinocchio's CRBA, the Coriolis/centrifugal terms from its RNEA)
  object (14)-(15):   m x_ddot = -sum_j f_j n_j + A_x^T lambda,
                      I omega_dot + omega x I omega = torques of -f_j n_j through x_0j + torsion + A_w^T lambda
  normal force (9):   f_j = k_f dr_j |dr_j| + b_fj d(dr_j)/dt  (negative: the finger would let go)
  torsion (10):       -b_j ((omega_tip - omega_obj) . n_j) n_j between tip and object
  rolling (1)-(7):    A(s) v = 0, two rows per finger (the tangents of its face)
The step is semi-implicit Euler with velocity projection: the forces at s give a free velocity,
the joint damping -C q_dot of (16) is taken implicitly (it is the stiffest mode: an explicit step
would need dt < 2e-4 s), and lambda is the impulse that puts the new velocity on the rolling
constraints extrapolated to the end of the step (the constraint forces are lambda / dt). After the
position update the velocity is projected, in the metric of M, onto A(s+) v = 0: the drift
correction. `constraint_residual` is |A v| of the state a snapshot reports (after the correction);
`drift` is |A(s+) v+| before it, what one step had to correct (its maximum is kept in drift_max).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from blindgrasp.control.gains import Gains, Terms
from blindgrasp.control.kinematics import NQ, HandKinematics
from blindgrasp.control.law import ControlOutput
from blindgrasp.control.paths import HAND_XML
from blindgrasp.control.rotations import quat_to_matrix
from blindgrasp.control.virtual_frame import check_tips
from blindgrasp.sim.backends.base import Backend
from blindgrasp.sim.backends.checks import ModelError, raise_for_status
from blindgrasp.sim.backends.fingertip import face_geometry
from blindgrasp.sim.backends.kernel_args import Physics
from blindgrasp.sim.backends.paper_kernels import (
    A0,
    A1,
    DRIFT,
    DRIFT_MAX,
    F0,
    F1,
    K0,
    K1,
    NV,
    O0,
    O1,
    R0,
    R1,
    STATE,
    STATE_SIZE,
    STEPS,
    U0,
    U1,
    T,
    contact_terms,
    control,
    paper_advance,
    paper_record,
    paper_sample,
)
from blindgrasp.sim.backends.snapshot import ROW_WIDTH
from blindgrasp.sim.gravity import gravity_of


def read_keyframe(path: Path, name: str) -> np.ndarray:
    """qpos of a keyframe of the MJCF: 13 joint angles, object position and wxyz quaternion."""
    for key in ET.parse(path).getroot().iter("key"):
        if key.get("name") == name:
            return np.array([float(v) for v in key.get("qpos").split()])
    raise ModelError(f"{path}: no keyframe named {name!r}")


def read_object(path: Path) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, body-frame inertia diagonal and half sizes of the body 'object'."""
    for body in ET.parse(path).getroot().iter("body"):
        if body.get("name") == "object":
            inertial, geom = body.find("inertial"), body.find("geom")
            return (
                float(inertial.get("mass")),
                np.array([float(v) for v in inertial.get("diaginertia").split()]),
                np.array([float(v) for v in geom.get("size").split()]),
            )
    raise ModelError(f"{path}: no body named 'object'")


class PaperBackend(Backend):
    """The constrained rigid-body model of the paper, Pinocchio for the fingers."""

    name = "paper"
    DEFAULT_DT = 2.0e-4  # s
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
        self.dyn = HandKinematics(self.mjcf)  # the physical hand: the controller has its own model of it
        self.model, self.data = self.dyn.model, self.dyn.data  # Pinocchio's, for the tests' reference
        self._chain = self.dyn.chain
        self.mass, self.inertia, self.half_size = read_object(self.mjcf)
        self.gravity = np.zeros(3)
        self.state = np.zeros(STATE_SIZE)  # get_state(): the kernel steps it in place
        for name, (lo, hi) in STATE.items():  # q, x, v, lam, ... are views into it
            if hi - lo > 1:
                setattr(self, name, self.state[lo:hi])
        self.R = self.state[R0:R1].reshape(3, 3)
        self._a_prev = self.state[A0:A1].reshape(6, NV)
        self._observer = self.state[O0:O1]  # the blind observer's state is part of the model's,
        self._command = self.state[K0:K1]  # and so are the targets the law is given steering the object
        self._felt = self.state[F0:F1]  # and the forces observer's
        self._init_observer(self.half_size, self.inertia)
        # The kernels' arguments of this backend's own (sim/backends/kernel_args.py).
        self._physics = Physics(self.radii, self.half_size, self.mass, self.inertia, self.gravity, None)
        self.last_output: ControlOutput | None = None
        self.reset()
        # Compile every kernel now (zero steps), not in the middle of the first run or of the app.
        paper_advance(
            0,
            self.control_every,
            self.dt,
            self.state,
            self._chain,
            self._law(),
            self._out,
            self._physics,
            self._push,
            self._observing,
        )
        self.record(0, 1)
        self.sample_row()

    # -- state -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.state[T])

    @property
    def steps(self) -> int:
        return int(self.state[STEPS])

    @property
    def drift(self) -> float:
        return float(self.state[DRIFT])

    @property
    def drift_max(self) -> float:
        return float(self.state[DRIFT_MAX])

    def reset(self, keyframe: str = "paper") -> None:
        qpos = read_keyframe(self.mjcf, keyframe)
        self.state[:] = 0.0
        self.push[:] = 0.0
        self.q[:] = qpos[:NQ]
        self.x[:] = qpos[NQ : NQ + 3]
        self.R[:] = quat_to_matrix(qpos[NQ + 3 : NQ + 7])
        self._init_grasp_frame(self.q)
        self._start_observer(self.q, self.v[:NQ], self.x, self.R)
        self._control()

    @property
    def object_mass(self) -> float:
        return self.mass

    def _joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q.copy(), self.v[:NQ].copy()

    def set_gravity(self, gravity) -> None:
        self.gravity[:] = gravity_of(gravity)  # in place: the kernels' Physics holds this array
        self.model.gravity.linear[:] = self.gravity
        self._settings_changed()  # u_g, when on, depends on it

    @property
    def gravity_vector(self) -> np.ndarray:
        return self.gravity.copy()

    @property
    def state_size(self) -> int:
        return STATE_SIZE

    def get_state(self) -> np.ndarray:
        return self.state.copy()

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=float)
        if state.shape != (STATE_SIZE,):
            raise ValueError(f"a {self.name} state has {STATE_SIZE} numbers, got shape {state.shape}")
        self.state[:] = state
        # The controller's read-outs at this instant; the torque held is the restored one.
        held = self.state[U0:U1].copy()
        self._control()
        self.state[U0:U1] = held
        self.watchdog.rebase()

    # -- the model ---------------------------------------------------------------------------
    def _tips(self, q: np.ndarray):
        """x0 (3, 3) and the stacked linear and angular tip Jacobians (9, 13) at q."""
        tips = self.dyn.tips(q)
        return tips.x0, tips.jac, tips.jac_angular

    def _control(self) -> None:
        """The controller at the present state (its torque held until its next evaluation)."""
        control(self.state, self._chain, self._law(), self._law_targets(), self._out, self._squeeze())
        self._publish_output(self._tips(self.q)[0])

    def _publish_output(self, x0: np.ndarray) -> None:
        torques, forces, frame, scalars = self._out[:4]
        if scalars[1] < 0.5:
            check_tips(x0)  # a degenerate virtual frame: DegenerateGraspError with the reason
        self.last_output = ControlOutput(
            torques[0].copy(),
            torques[1].copy(),
            torques[2].copy(),
            torques[3].copy(),
            frame[0].copy(),
            frame[1].copy(),
            frame[2:5].copy(),
            x0,
            forces.copy(),
            float(scalars[0]),
        )

    def step(self, n: int = 1) -> None:
        """n steps in one compiled call (paper_kernels.paper_advance); SimulationDiverged when the
        state goes bad."""
        status = self._call(
            paper_advance,
            n,
            self.control_every,
            self.dt,
            self.state,
            self._chain,
            self._law(),
            self._out,
            self._physics,
            self._push,
            self._observing,
        )
        self._raise_for(status)
        self._publish_output(self._tips(self.q)[0])

    def _record_into(self, rows: np.ndarray, per_sample: int) -> tuple[int, int]:
        done, status = self._call(
            paper_record,
            per_sample,
            self.control_every,
            self.dt,
            rows,
            self.state,
            self._chain,
            self._law(),
            self._out,
            self._physics,
            self._push,
            self._observing,
        )
        if status == 0:  # as step(): a bad state is the caller's SimulationDiverged, not a degenerate frame
            self._publish_output(self._tips(self.q)[0])
        return done, status

    def sample_row(self) -> np.ndarray:
        row = np.empty(ROW_WIDTH)
        self._call(paper_sample, row, self.state, self._chain, self._law(), self._out, self._physics, self._push)
        return row

    def _raise_for(self, status: int) -> None:
        def depth(j: int) -> float:
            return face_geometry(self._tips(self.q)[0], self.x, self.R, self.radii, self.half_size)[0][j]

        raise_for_status(status, self.time, depth, self.radii)

    # -- observation ---------------------------------------------------------------------------
    def state_terms(self):
        x0, jl, ja = self._tips(self.q)
        return x0, contact_terms(x0, jl, ja, self.x, self.R, self.v, self.radii, self.half_size)
