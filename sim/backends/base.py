"""The interface every simulation backend offers.

A backend owns the physical state and steps it with the blind controller's torques; the
controller sees only q and q_dot. The *truth* (object pose, contacts) is in its snapshots, for
display and logging only (sim/backends/snapshot.py).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path

import numba
import numpy as np

from blindgrasp.control import BlindController, Gains, HandKinematics, Targets, Terms, virtual_frame, virtual_position
from blindgrasp.control.errors import ConfigError
from blindgrasp.control.force_observer import (
    K_O,
    W_ON,
    W_SLIP_AWARE,
    WORK_COLUMNS,
    Feel,
    check_feel,
    force_start,
    new_switches,
    steps_for,
)
from blindgrasp.control.force_observer import STATE_SIZE as FELT_SIZE
from blindgrasp.control.gravity import pack_terms
from blindgrasp.control.kinematics import NQ, joint_frames, tip_kinematics
from blindgrasp.control.law import pack_gains, pack_targets
from blindgrasp.control.observer import STATE_SIZE as OBSERVER_SIZE
from blindgrasp.control.observer import Known, new_observer_work, observer_start
from blindgrasp.control.paths import HAND_XML
from blindgrasp.control.steer import COMMAND_SIZE, GOAL_SIZE, check_steer, new_steer_work, object_goal, pack_goal
from blindgrasp.sim.backends.checks import SimulationDiverged, Watchdog
from blindgrasp.sim.backends.fingertip import CAN_SLIP, CONTACT_DEPTH, FACE_AXIS, FACE_SIGN, TANGENTS, pair_friction
from blindgrasp.sim.backends.kernel_args import Felt, Law, Observer, Push, entry_point, new_law_out
from blindgrasp.sim.backends.observing import squeeze_of
from blindgrasp.sim.backends.push import P_ANCHOR_R, P_ANCHOR_X, P_SPRING, P_WRENCH, new_push
from blindgrasp.sim.backends.snapshot import ROW_WIDTH, Snapshot, snapshot_from_flat


class Backend(ABC):
    """What the CLI and the web app need of a simulation.

    mjcf: the hand + object model (the controller's own model of the hand is read from it too);
    dt: physics step [s]; control_every: the controller runs every this many physics steps and
    its torque is held in between (the joint damping and the contact law act at the physics rate).
    """

    name: str
    DEFAULT_DT: float
    MAX_DT: float

    def __init__(
        self,
        mjcf: Path | str = HAND_XML,
        dt: float | None = None,
        control_every: int = 1,
        gains: Gains | None = None,
        terms: Terms | None = None,
    ) -> None:
        self.mjcf = Path(mjcf)
        self.dt = float(self.DEFAULT_DT if dt is None else dt)
        if not (0.0 < self.dt <= self.MAX_DT):
            raise ConfigError(
                f"dt must lie in (0, {self.MAX_DT:g}] s for the {self.name} backend, got {dt!r} "
                f"(the default {self.DEFAULT_DT:g} s is stable)"
            )
        if isinstance(control_every, bool) or int(control_every) != control_every or not 1 <= control_every <= 100:
            raise ConfigError(f"control_every must be a whole number in [1, 100], got {control_every!r}")
        self.control_every = int(control_every)
        self.controller = BlindController(HandKinematics(self.mjcf))
        self.radii = self.controller.radii
        self.gains = gains or Gains()
        self.terms = terms or Terms()
        self.targets: Targets | None = None
        self.grasp_frame: tuple[np.ndarray, np.ndarray] | None = None  # (x_M(0), R~(0))
        self.watchdog = Watchdog()
        self._steps = 0
        self._terms_packed: tuple[tuple, np.ndarray] | None = None
        self.push_params = new_push()  # read by the compiled step (sim/backends/push.py)
        self.push = np.zeros(6)  # the wrench of the last step (the samples report it)
        # the kernels' arguments (sim/backends/kernel_args.py), with the push's scratch
        self._push = Push(self.push_params, self.push, np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3))
        self._out = new_law_out(NQ)  # the controller's outputs at its last evaluation (the kernels write them)
        self._law_group: Law | None = None
        self._entries: dict = {}  # (kernel, the Law's numba type) -> its compiled entry (_call)
        self._law_type = None  # numba's type of the present Law (its arrays' dtypes, ranks, layouts)
        self._observer = np.zeros(OBSERVER_SIZE)  # the blind observer's state (a subclass may make it a view)
        self._felt = np.zeros(FELT_SIZE)  # the forces observer's (likewise)
        self._felt_switches = new_switches()  # on, slip-aware (set_force_observer)
        # Steering the object (control/steer.py): the mode, the targets the law is given then (state,
        # like the observer's; a subclass may make it a view), the goal the kernels read.
        self.steer = "virtual"
        self._command = np.zeros(COMMAND_SIZE)
        self._goal = np.zeros(GOAL_SIZE)
        self._grasp_pose: tuple[np.ndarray, np.ndarray] | None = None  # x(0), R(0): the observer's start

    @property
    @abstractmethod
    def time(self) -> float: ...

    @property
    def steps(self) -> int:
        """Physics steps since the last reset."""
        return self._steps

    @abstractmethod
    def reset(self, keyframe: str = "paper") -> None:
        """Back to the keyframe; targets become the grasp-time virtual frame (x_M(0), R~(0))."""

    @abstractmethod
    def step(self, n: int = 1) -> None:
        """Advance n physics steps; raises SimulationDiverged when the state goes bad."""

    @abstractmethod
    def sample_row(self) -> np.ndarray:
        """The present instant as a flat sample row (ROW), from the backend's compiled sample."""

    def snapshot(self) -> Snapshot:
        return snapshot_from_flat(self.sample_row())

    @abstractmethod
    def set_gravity(self, gravity) -> None:
        """True (along -z), False, or a vector [m/s^2]."""

    @property
    @abstractmethod
    def gravity_vector(self) -> np.ndarray: ...

    @property
    def gravity_on(self) -> bool:
        return bool(np.any(self.gravity_vector != 0.0))

    # -- pushes the controller cannot see (sim/backends/push.py) --------------------------------------------
    def set_push_wrench(self, wrench) -> None:
        """The constant part of the push: force [N] and torque [N m], world frame, at the centre of mass."""
        wrench = np.asarray(wrench, dtype=float)
        present = self.push_params[P_WRENCH : P_WRENCH + 6]
        if wrench.shape == (6,) and (present == wrench).all():  # the common case (the loop asks each step)
            return
        if wrench.shape != (6,) or not np.all(np.isfinite(wrench)):
            raise ConfigError(f"a push wrench is 6 finite numbers, got {wrench.tolist()}")
        self.push_params[P_WRENCH : P_WRENCH + 6] = wrench
        self.watchdog.rebase()  # energy goes in: the watchdog starts afresh

    def set_push_spring(self, position=None, rotation=None) -> None:
        """Pull the object toward a pose with the push spring (None: let go)."""
        if position is None:
            self.push_params[P_SPRING] = 0.0
        else:
            self.push_params[P_ANCHOR_X : P_ANCHOR_X + 3] = position
            rotation = np.eye(3) if rotation is None else rotation
            self.push_params[P_ANCHOR_R : P_ANCHOR_R + 9] = np.ravel(rotation)
            self.push_params[P_SPRING] = 1.0
        self.watchdog.rebase()

    @property
    @abstractmethod
    def state_size(self) -> int:
        """Length of get_state()."""

    @abstractmethod
    def get_state(self) -> np.ndarray:
        """(state_size,) float64: everything the physics needs to go on from here bit for bit
        (not the gains, targets, term switches or gravity: the caller keeps those)."""

    @abstractmethod
    def set_state(self, state: np.ndarray) -> None:
        """Go back to a get_state() of this backend (set gains, terms and gravity first)."""

    @abstractmethod
    def _record_into(self, rows: np.ndarray, per_sample: int) -> tuple[int, int]:
        """Fill rows (n, ROW_WIDTH), one after every per_sample steps, in one compiled call:
        (the rows done, the kernel's status)."""

    @abstractmethod
    def _raise_for(self, status: int) -> None:
        """Raise what a kernel's status says (SimulationDiverged, TipThrough); nothing for 0."""

    def record(self, n_samples: int, per_sample: int) -> np.ndarray:
        """n_samples flat sample rows, one after every per_sample physics steps, in one compiled
        call. On a divergence SimulationDiverged is raised with the rows before it in .rows."""
        rows = np.empty((n_samples, ROW_WIDTH))
        done, status = self._record_into(rows, per_sample)
        try:
            self._raise_for(status)
        except SimulationDiverged as exc:
            exc.rows = rows[:done]
            raise
        return rows

    def step_sampled(self, n: int) -> np.ndarray:
        """step(n), then checked_row(), in one compiled call (the same numbers: record(1, n))."""
        return self._checked(self.record(1, n)[0])

    def checked_snapshot(self) -> Snapshot:
        """snapshot(), passed through the watchdog (raises SimulationDiverged)."""
        return snapshot_from_flat(self.checked_row())

    def checked_row(self) -> np.ndarray:
        """sample_row(), passed through the watchdog (raises SimulationDiverged). The row is checked
        as it comes from the compiled sample (the app does this every 10 ms of simulated time)."""
        return self._checked(self.sample_row())

    def _checked(self, row: np.ndarray) -> np.ndarray:
        _, why = self.watchdog.check_rows(row[None])
        if why is not None:
            raise SimulationDiverged(why)
        return row

    # A change of target, gains or switches takes effect at once: the controller is evaluated
    # again, so the torque of the next step and the potential the next snapshot reports belong
    # to the new settings (the watchdog re-bases on that snapshot).
    def set_targets(self, targets: Targets) -> None:
        self.targets = targets
        self._update_goal()
        self._settings_changed()

    def set_steer(self, mode: str) -> None:
        """Steer "virtual" (the paper's: the targets are the virtual frame's) or "object" (they are the
        object's, reached through targets corrected from the blind observer: control/steer.py).
        Switched to "object", the law starts from the targets as given."""
        check_steer(mode)
        if mode == self.steer:
            return
        self.steer = mode
        if mode == "object" and self.targets is not None:
            self._command[:] = pack_targets(self.targets)
        self._update_goal()
        self._settings_changed()

    def _update_goal(self) -> None:
        if self.targets is None or self._grasp_pose is None or self.grasp_frame is None:
            return
        x_obj_d, R_obj_d = object_goal(self.targets.x_d, self.targets.r_d, self.grasp_frame, *self._grasp_pose)
        self._goal[:] = pack_goal(self.steer, x_obj_d, R_obj_d, self.control_every * self.dt)

    def _law(self) -> Law:
        """The controller's inputs to the kernels at the present settings (made again when they change)."""
        ctl = self.controller
        gains, target = ctl._pack("gains", self.gains, pack_gains), ctl._pack("targets", self.targets, pack_targets)
        terms, law = self.terms_vector(), self._law_group
        if law is None or law.gains is not gains or law.target is not target or law.terms is not terms:
            law = self._law_group = Law(self.radii, gains, target, terms)
            # New arrays, most likely of the same types: the entries found for those serve them (a
            # lookup types every group, 0.7 ms; the Law alone, 0.04 ms: every set-point makes a Law)
            self._law_type = numba.typeof(law)
        return law

    def _call(self, kernel, *args):
        """kernel(*args) for a kernel the backend calls often from Python (a step, a sample row):
        through its entry for these arguments' types (kernel_args.entry_point), looked up once per
        type of Law (the other groups are the backend's for its life, made once)."""
        key = (kernel, self._law_type)
        entry = self._entries.get(key)
        if entry is None:
            entry = self._entries[key] = entry_point(kernel, args)
        return entry(*args)

    def _law_targets(self) -> np.ndarray:
        """The targets the law is given now: the corrected ones when it steers the object."""
        if self.steer == "object":
            return self._command
        return self.controller._pack("targets", self.targets, pack_targets)

    def set_gains(self, gains: Gains) -> None:
        self.gains = gains
        self._settings_changed()

    def set_terms(self, terms: Terms) -> None:
        self.terms = terms
        self._settings_changed()

    @property
    @abstractmethod
    def object_mass(self) -> float:
        """The object's mass [kg] (what u_g assumes it is: known before the grasp)."""

    def terms_vector(self) -> np.ndarray:
        """The packed terms for the compiled controller (control/gravity.py): the switches, and
        for u_g the gravity and object mass it assumes (the true ones: the mount and the object
        are known; the object's pose is not)."""
        gravity = self.gravity_vector
        key = (self.terms, tuple(gravity))
        if self._terms_packed is None or self._terms_packed[0] != key:
            self._terms_packed = (key, pack_terms(self.terms, gravity, self.object_mass))
        return self._terms_packed[1]

    def _settings_changed(self) -> None:
        if self.targets is not None and getattr(self, "last_output", None) is not None:
            self._control()
        self.watchdog.rebase()

    @abstractmethod
    def _control(self) -> None:
        """Evaluate the controller at the present state and apply its torque."""

    def apply_scenario(self, scenario) -> None:
        """The scenario's gains, terms and steering (if it sets them) and gravity, then its initial
        posture (a sim.scenario.Scenario)."""
        self.set_gains(scenario.gains)
        if scenario.terms is not None:
            self.set_terms(scenario.terms)
        if scenario.steer is not None:
            self.set_steer(scenario.steer)
        self.set_gravity(scenario.gravity_vector)
        self.push_params[:] = new_push()
        self.reset(scenario.keyframe)

    # -- the observers (control/observer.py, control/force_observer.py), stepped in the kernels ---------------
    def _init_observer(self, half_size: np.ndarray, inertia: np.ndarray) -> None:
        """What the observers are told about the object and the contacts on this backend (no pose
        yet: that is the grasp's, given at each reset): the faces, the object's size and inertia,
        where the no-slip point is, the pairs' friction and whether the contacts can slip."""
        faces = FACE_AXIS.astype(np.int64), FACE_SIGN.astype(float), TANGENTS.astype(np.int64)
        self._known = Known(
            np.asarray(self.radii, dtype=float),
            np.asarray(half_size, dtype=float).copy(),
            *faces,
            float(CONTACT_DEPTH[self.name]),
            np.asarray(inertia, dtype=float).copy(),
        )
        step = self.control_every * self.dt
        feel = check_feel(Feel(pair_friction(self.mjcf), 1.0 if CAN_SLIP[self.name] else 0.0, K_O, steps_for(step)))
        felt = Felt(self._felt, feel, self._felt_switches, np.empty((3, NQ)), np.empty((NQ, WORK_COLUMNS)))
        self._observing = Observer(
            self._observer, self._known, step, self._command, self._goal, felt, new_observer_work(), new_steer_work()
        )

    def set_force_observer(self, on: bool = True, slip_aware: bool = True) -> None:
        """The forces observer on or off, and whether the blind observer is told its contact codes
        (slip-aware). Off, every array a run records but the forces observer's own is what it was
        without it; switched on again, it starts afresh at the present state."""
        was_on = self._felt_switches[W_ON] > 0.5
        self._felt_switches[W_ON], self._felt_switches[W_SLIP_AWARE] = float(on), float(slip_aware)
        if on and not was_on:
            self._start_felt(*self._joint_state())
        self._settings_changed()  # the squeeze factor the law is given may change with it

    @property
    def force_observer(self) -> tuple[bool, bool]:
        """(on, slip-aware): set_force_observer's switches."""
        return bool(self._felt_switches[W_ON] > 0.5), bool(self._felt_switches[W_SLIP_AWARE] > 0.5)

    def _squeeze(self) -> float:
        """The reflex's factor on the squeeze's f_d now (the forces observer's; 1.0 without it)."""
        return float(squeeze_of(self._observing.felt))

    @abstractmethod
    def _joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The present q, q_dot (13 each)."""

    def _start_felt(self, q, qd) -> None:
        q, qd = np.array(q[:NQ], dtype=float), np.array(qd[:NQ], dtype=float)
        rot, pos = joint_frames(q, *self.controller.kinematics.chain[:4])
        force_start(self._felt, rot, pos, qd, self.gravity_vector, self.controller.kinematics.chain)

    def _start_observer(self, q, qd, x, R) -> None:
        """Start the observer at the grasp (the reset's instant, after _init_grasp_frame): its
        estimate is the declared x(0), R(0), the object's pose there, and q, q_dot give its first
        twist. The object's set-points are relative to that pose, and the law starts from the
        targets as given."""
        q, qd = np.array(q[:NQ], dtype=float), np.array(qd[:NQ], dtype=float)
        x0, jl, ja = tip_kinematics(q, *self.controller.kinematics.chain[:6])
        self._grasp_pose = (np.array(x, dtype=float), np.array(R, dtype=float))
        observer_start(self._observer, x0, jl, ja, qd, *self._grasp_pose, self._known)
        self._start_felt(q, qd)
        self._command[:] = pack_targets(self.targets)
        self._update_goal()

    def _init_grasp_frame(self, q: np.ndarray) -> None:
        x0 = self.controller.kinematics.tips(q).x0
        self.grasp_frame = (virtual_position(x0), virtual_frame(x0).r)
        self.targets = Targets(*self.grasp_frame)
        self.watchdog.rebase()
