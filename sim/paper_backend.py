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
import pinocchio as pin

from control.gains import Gains, Terms
from control.kinematics import NQ, HandKinematics
from control.law import ControlOutput
from control.paths import HAND_XML
from control.rotations import quat_to_matrix
from sim.backend import GRAVITY, Backend, ModelError, SimulationDiverged, Snapshot
from sim.fingertip import elastic_energy, face_geometry
from sim.paper_kernels import NV, contact_terms, paper_step, project_velocity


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
            return (float(inertial.get("mass")), np.array([float(v) for v in inertial.get("diaginertia").split()]),
                    np.array([float(v) for v in geom.get("size").split()]))  # fmt: skip
    raise ModelError(f"{path}: no body named 'object'")


class PaperBackend(Backend):
    """The constrained rigid-body model of the paper, Pinocchio for the fingers."""

    name = "paper"
    DEFAULT_DT = 2.0e-4  # s
    MAX_DT = 1e-3

    def __init__(self, mjcf: Path | str = HAND_XML, dt: float | None = None, control_every: int = 1,
                 gains: Gains | None = None, terms: Terms | None = None) -> None:  # fmt: skip
        super().__init__(mjcf, dt, control_every, gains, terms)
        self.dyn = HandKinematics(self.mjcf)  # its own Pinocchio model/data: the controller has its own
        self.model, self.data = self.dyn.model, self.dyn.data
        self.mass, self.inertia, self.half_size = read_object(self.mjcf)
        self.gravity = np.zeros(3)
        self.model.gravity.linear[:] = self.gravity
        self.last_output: ControlOutput | None = None
        self.reset()

    # -- state -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._t

    def reset(self, keyframe: str = "paper") -> None:
        qpos = read_keyframe(self.mjcf, keyframe)
        self.q = qpos[:NQ].copy()
        self.x = qpos[NQ : NQ + 3].copy()
        self.R = quat_to_matrix(qpos[NQ + 3 : NQ + 7])
        self.v = np.zeros(NV)
        self._t = 0.0
        self._steps = 0
        self.drift = 0.0
        self.drift_max = 0.0
        self.lam = np.zeros(6)
        self._a_prev = np.zeros((6, NV))
        self._has_prev = False
        self._init_grasp_frame(self.q)
        self._tips_cache = self._tips(self.q)
        self._control()

    def set_gravity(self, on: bool) -> None:
        self.gravity = np.array([0.0, 0.0, -GRAVITY]) if on else np.zeros(3)
        self.model.gravity.linear[:] = self.gravity
        self.watchdog.rebase()

    @property
    def gravity_on(self) -> bool:
        return bool(self.gravity[2] != 0.0)

    # The state: q, x, R, v, lambda, the previous constraint matrix (the step extrapolates it),
    # whether there is one, time, step count, drift (last, largest), the torque held between
    # controller runs and the joint damping in force.
    _LAYOUT = (("q", NQ), ("x", 3), ("R", 9), ("v", NV), ("lam", 6), ("_a_prev", 6 * NV), ("_has_prev", 1),
               ("_t", 1), ("_steps", 1), ("drift", 1), ("drift_max", 1), ("_u_explicit", NQ),
               ("_damping", NQ))  # fmt: skip

    @property
    def state_size(self) -> int:
        return sum(n for _, n in self._LAYOUT)

    def get_state(self) -> np.ndarray:
        return np.concatenate([np.ravel(np.asarray(getattr(self, name), dtype=float)) for name, _ in self._LAYOUT])

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=float)
        if state.shape != (self.state_size,):
            raise ValueError(f"a {self.name} state has {self.state_size} numbers, got shape {state.shape}")
        shapes = {"R": (3, 3), "_a_prev": (6, NV)}
        start = 0
        for name, n in self._LAYOUT:
            value = state[start : start + n]
            start += n
            if n == 1:
                value = {"_has_prev": bool, "_steps": int}.get(name, float)(value[0])
            else:
                value = value.reshape(shapes.get(name, (n,))).copy()
            setattr(self, name, value)
        self._tips_cache = self._tips(self.q)
        self.last_output = self.controller(self.q, self.v[:NQ], self.gains, self.targets, self.terms)
        self.watchdog.rebase()

    # -- the model ---------------------------------------------------------------------------
    def _tips(self, q: np.ndarray):
        """x0 (3, 3) and the stacked linear and angular tip Jacobians (9, 13) at q."""
        tips = self.dyn.tips(q)
        return tips.x0, tips.jac, tips.jac_angular

    def _control(self) -> None:
        self.last_output = self.controller(self.q, self.v[:NQ], self.gains, self.targets, self.terms)
        self._damping = self.gains.damping(self.terms)
        self._u_explicit = self.last_output.u + self._damping * self.v[:NQ]  # -C q_dot is taken implicitly

    def step(self, n: int = 1) -> None:
        model, data = self.model, self.data
        zero = np.zeros(NQ)
        for _ in range(n):
            x0, jl, ja = self._tips_cache
            m_q = pin.crba(model, data, self.q)
            h_q = pin.rnea(model, data, self.q, self.v[:NQ], zero)  # Coriolis, centrifugal (and gravity)
            self.q, self.x, self.R, self.v, self.lam, self._a_prev = paper_step(
                self.q, self.x, self.R, self.v, x0, jl, ja, m_q, h_q, self._u_explicit, self._damping,
                self.radii, self.half_size, self.mass, self.inertia, self.gravity, self.dt, self._a_prev,
                self._has_prev,
            )  # fmt: skip
            self._has_prev = True
            # Drift correction at the new configuration (its tips serve the next step too).
            self._tips_cache = x0, jl, ja = self._tips(self.q)
            A = contact_terms(x0, jl, ja, self.x, self.R, self.v, self.radii, self.half_size)[5]
            self.v, drift = project_velocity(self.v, A, pin.crba(model, data, self.q), self.mass, self.inertia)
            self.drift = float(drift)
            self.drift_max = max(self.drift_max, self.drift)
            self._t += self.dt
            self._steps += 1
            if self._steps % self.control_every == 0:
                self._control()
        self._check()

    def _check(self) -> None:
        if not (np.isfinite(self.v).all() and np.isfinite(self.q).all() and np.isfinite(self.R).all()):
            raise SimulationDiverged(f"t = {self._t:.4f} s: the state is not finite (NaN/Inf)")
        dr = face_geometry(self._tips_cache[0], self.x, self.R, self.radii, self.half_size)[0]
        through = np.flatnonzero(dr >= self.radii)
        if through.size:
            raise SimulationDiverged(f"t = {self._t:.4f} s: fingertip {through[0]} went through the object "
                                     f"(Delta r = {dr[through[0]] * 1e3:.1f} mm)")  # fmt: skip

    # -- observation ---------------------------------------------------------------------------
    def state_terms(self):
        x0, jl, ja = self._tips_cache
        return x0, contact_terms(x0, jl, ja, self.x, self.R, self.v, self.radii, self.half_size)

    def kinetic_energy(self) -> float:
        m_q = pin.crba(self.model, self.data, self.q)
        qd, xd, w = self.v[:NQ], self.v[NQ : NQ + 3], self.v[NQ + 3 :]
        return float(0.5 * (qd @ m_q @ qd + self.mass * xd @ xd + w @ (self.inertia * w)))

    def snapshot(self) -> Snapshot:
        out = self.last_output
        x0, (dr, normals, points, _, _, A, f, _) = self.state_terms()
        elastic = elastic_energy(dr, bilateral=True)
        gravity = -float(self.mass * (self.gravity @ self.x)) + float(
            pin.computePotentialEnergy(self.model, self.data, self.q)
        )
        residual = float(np.abs(A @ self.v).max())
        return Snapshot(
            t=self._t, q=self.q.copy(), qd=self.v[:NQ].copy(), u=out.u.copy(),
            tip_forces=out.forces.copy(), x0=x0,
            x_m=out.x_m.copy(), r_virtual=out.r_virtual.copy(), x_d=self.targets.x_d.copy(),
            r_d=self.targets.r_d.copy(), x=self.x.copy(), R=self.R.copy(), v=self.v[NQ : NQ + 3].copy(),
            omega=self.R @ self.v[NQ + 3 :], f=f, dr=dr, contact_point=points, contact_normal=normals,
            in_contact=f > 0.0, slip=np.zeros(3), energy=self.kinetic_energy() + elastic + out.potential + gravity,
            constraint_residual=residual, multipliers=self.lam.copy(),
        )  # fmt: skip
