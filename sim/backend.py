"""The interface every simulation backend offers, and the state snapshot it returns.

A backend owns the physical state and steps it with the blind controller's torques; the
controller sees only q and q_dot. The *truth* (object pose, contacts) is exposed here for
display and logging only.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from control import BlindController, Gains, HandKinematics, Targets, Terms, virtual_frame, virtual_position
from control.errors import BlindgraspError, ConfigError
from control.gravity import pack_terms
from control.paths import HAND_XML
from sim.push import P_ANCHOR_R, P_ANCHOR_X, P_SPRING, P_WRENCH, new_push

GRAVITY = 9.81  # m/s^2, along -z when the gravity switch is on (the paper's model has none)


def gravity_of(gravity) -> np.ndarray:
    """Gravity as a vector [m/s^2] from True (along -z), False, or a vector."""
    if isinstance(gravity, bool | np.bool_):
        return np.array([0.0, 0.0, -GRAVITY]) if gravity else np.zeros(3)
    vector = np.asarray(gravity, dtype=float)
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise ConfigError(f"gravity: expected true, false or 3 finite numbers, got {gravity!r}")
    return vector


class SimulationDiverged(BlindgraspError, RuntimeError):
    """The state became non-finite or unphysical; the message says which and when."""


class TipThrough(SimulationDiverged):
    """A fingertip went through the object (Delta r >= r): past the hemisphere's contact law (9).

    A physical event at the model's limit (a hard push, a gain too high), reported as that and
    not as a numerical failure; the state from here on is beyond what the model describes."""

    @classmethod
    def of(cls, t: float, finger: str, depth: float, radius: float) -> TipThrough:
        return cls(f"t = {t:.4f} s: the {finger} fingertip went through the object "
                   f"(Delta r = {depth * 1e3:.1f} mm >= r = {radius * 1e3:.0f} mm)")  # fmt: skip


class ModelError(ConfigError):
    """The MJCF lacks something a backend needs (a keyframe, a body, a site)."""


@dataclass(frozen=True, slots=True)
class Snapshot:
    """One instant of a run. Fingers in the order index, middle, thumb; world frame throughout."""

    t: float
    q: np.ndarray  # (13,)
    qd: np.ndarray  # (13,)
    u: np.ndarray  # (13,) controller torque (27), including its -C q_dot
    tip_forces: np.ndarray  # (3, 3, 3) [term s/x/r, finger, xyz]: what each term asks of each tip
    x0: np.ndarray  # (3, 3) fingertip centres
    x_m: np.ndarray  # (3,) virtual position (17)
    r_virtual: np.ndarray  # (3, 3) virtual frame R~ (19)-(21)
    x_d: np.ndarray  # (3,) target position
    r_d: np.ndarray  # (3, 3) target attitude
    # The truth, never fed to the controller:
    x: np.ndarray  # (3,) object centre
    R: np.ndarray  # (3, 3) object attitude
    v: np.ndarray  # (3,) object linear velocity
    omega: np.ndarray  # (3,) object angular velocity (world frame)
    f: np.ndarray  # (3,) normal force of each fingertip [N] (<= 0: detached)
    dr: np.ndarray  # (3,) deformation Delta r_j (8) [m] (< 0: a gap)
    contact_point: np.ndarray  # (3, 3) p_j = x_0j - (r_j - Delta r_j) n_j
    contact_normal: np.ndarray  # (3, 3) the face's outward normal n_j
    in_contact: np.ndarray  # (3,) bool
    slip: np.ndarray  # (3,) tangential slip distance accumulated at each contact [m]
    energy: float  # kinetic + elastic + the controller's potentials [J]
    constraint_residual: float | None  # rolling-constraint residual (paper backend), else None
    multipliers: np.ndarray | None = None  # (6,) rolling-constraint forces lambda [N] (paper backend)
    push: np.ndarray = field(default_factory=lambda: np.zeros(6))  # (6,) external force [N], torque [N m] on the object


# Every array of a Snapshot: name -> per-sample shape, in the order of a flat sample row (what
# the compiled sample functions of the backends write, ROW[name] its slice; ROW_WIDTH floats).
SNAPSHOT_COLUMNS: dict[str, tuple[int, ...]] = {
    "t": (), "q": (13,), "qd": (13,), "u": (13,), "tip_forces": (3, 3, 3), "x0": (3, 3), "x_m": (3,),
    "r_virtual": (3, 3), "x_d": (3,), "r_d": (3, 3), "x": (3,), "R": (3, 3), "v": (3,), "omega": (3,),
    "f": (3,), "dr": (3,), "contact_point": (3, 3), "contact_normal": (3, 3), "in_contact": (3,), "slip": (3,),
    "energy": (), "constraint_residual": (), "multipliers": (6,), "push": (6,),
}  # fmt: skip
ROW: dict[str, slice] = {}
_at = 0
for _name, _shape in SNAPSHOT_COLUMNS.items():
    ROW[_name] = slice(_at, _at + int(np.prod(_shape)) if _shape else _at + 1)
    _at = ROW[_name].stop
ROW_WIDTH = _at
# The offsets as plain ints, for the compiled sample functions.
(R_T, R_Q, R_QD, R_U, R_TIP_FORCES, R_X0, R_X_M, R_R_VIRTUAL, R_X_D, R_R_D, R_X, R_R, R_V, R_OMEGA, R_F, R_DR,
 R_CONTACT_POINT, R_CONTACT_NORMAL, R_IN_CONTACT, R_SLIP, R_ENERGY, R_RESIDUAL, R_MULTIPLIERS,
 R_PUSH) = (ROW[k].start for k in SNAPSHOT_COLUMNS)  # fmt: skip


@njit(cache=True, inline="always")  # inlined into the samples (a call per row costs)
def object_energy(kinetic, potential, x, v, w_body, mass, inertia, gravity):
    """kinetic and potential with the object's added: its kinetic energy (v world frame, w_body
    its own) and its gravity potential."""
    for i in range(3):
        kinetic += 0.5 * (mass * v[i] ** 2 + inertia[i] * w_body[i] ** 2)
        potential -= mass * gravity[i] * x[i]
    return kinetic, potential


@njit(cache=True, inline="always")
def write_row(row, t, q, qd, out_torques, out_forces, x0, out_frame, target, x, R, v, w_body, f, dr, in_contact,
              slip, points, normals, energy, residual, multipliers, push):  # fmt: skip
    """One flat sample row in the order of SNAPSHOT_COLUMNS: both backends' compiled samples end
    here. out_* are the controller's last outputs (torques, forces, x_M / x_M_dot / R~); omega is
    written in the world frame from the body-frame w_body."""
    row[R_T] = t
    row[R_Q : R_Q + q.shape[0]] = q
    row[R_QD : R_QD + qd.shape[0]] = qd
    row[R_U : R_U + q.shape[0]] = out_torques[0]
    row[R_TIP_FORCES : R_TIP_FORCES + 27] = out_forces.ravel()
    row[R_X0 : R_X0 + 9] = x0.ravel()
    row[R_X_M : R_X_M + 3] = out_frame[0]
    row[R_R_VIRTUAL : R_R_VIRTUAL + 9] = out_frame[2:5].ravel()
    row[R_X_D : R_X_D + 3] = target[0:3]
    row[R_R_D : R_R_D + 9] = target[3:12]
    row[R_X : R_X + 3] = x
    row[R_R : R_R + 9] = R.ravel()
    row[R_V : R_V + 3] = v
    for i in range(3):
        row[R_OMEGA + i] = R[i, 0] * w_body[0] + R[i, 1] * w_body[1] + R[i, 2] * w_body[2]
        row[R_F + i] = f[i]
        row[R_DR + i] = dr[i]
        row[R_IN_CONTACT + i] = in_contact[i]
        row[R_SLIP + i] = slip[i]
    row[R_CONTACT_POINT : R_CONTACT_POINT + 9] = points.ravel()
    row[R_CONTACT_NORMAL : R_CONTACT_NORMAL + 9] = normals.ravel()
    row[R_ENERGY] = energy
    row[R_RESIDUAL] = residual
    row[R_MULTIPLIERS : R_MULTIPLIERS + 6] = multipliers
    row[R_PUSH : R_PUSH + 6] = push


def snapshot_from_flat(row: np.ndarray) -> Snapshot:
    """The Snapshot of a flat sample row (NaN residual and multipliers: the backend has none)."""
    values = {}
    for name, shape in SNAPSHOT_COLUMNS.items():
        value = row[ROW[name]]
        values[name] = float(value[0]) if not shape else value.reshape(shape).copy()
    for name in ("constraint_residual", "multipliers"):
        if not np.all(np.isfinite(values[name])):
            values[name] = None
    values["in_contact"] = values["in_contact"] > 0.5
    return Snapshot(**values)


class Watchdog:
    """Checks each recorded snapshot: finite, no tip through the object, bounded energy and
    constraint residual. With constant targets the total energy never rises (the paper's
    passivity argument); after a change of target or gain it is re-based on the next sample, so
    only growth far beyond that (x GROWTH + MARGIN J: gravity and transients) counts. A push does
    work on the object: while one acts (the row's push is not zero) the energy is not checked, and
    the first sample after it is the new reference."""

    GROWTH = 10.0
    MARGIN = 0.05  # J
    MAX_RESIDUAL = 1e-5  # rolling-constraint residual beyond which a run has diverged (paper backend)
    WARN_RESIDUAL = MAX_RESIDUAL / 10  # ... and beyond which the app warns while it still runs

    def __init__(self) -> None:
        self.reference: float | None = None

    def rebase(self) -> None:
        self.reference = None

    _FINITE = np.concatenate([np.arange(ROW[c].start, ROW[c].stop) for c in ("q", "qd", "x", "R", "u", "f", "energy")])

    def check_rows(self, rows: np.ndarray) -> tuple[int, str | None]:
        """check() for a block of flat sample rows (n, ROW_WIDTH), vectorised: (how many rows are
        good, and why the next one is not, or None)."""
        if not len(rows):
            return 0, None
        energy, residual = rows[:, R_ENERGY], rows[:, R_RESIDUAL]
        pushed = np.any(rows[:, R_PUSH : R_PUSH + 6] != 0.0, axis=1)
        reference = np.full(len(rows), np.inf)  # pushed rows: the energy is not judged
        edges = [0, *(np.flatnonzero(np.diff(pushed)) + 1), len(rows)]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            if pushed[a]:
                self.reference = None  # the first sample after the push is the new reference
                continue
            if self.reference is None:
                self.reference = float(energy[a])
            reference[a:b] = self.reference
        limit = self.GROWTH * np.maximum(reference, 0.0) + self.MARGIN
        finite = np.isfinite(rows[:, self._FINITE]).all(axis=1)
        grows = energy > limit
        bad_residual = np.isfinite(residual) & (residual > self.MAX_RESIDUAL)
        bad = ~finite | grows | bad_residual
        if not bad.any():
            return len(rows), None
        k = int(np.argmax(bad))
        return k, self._reason(rows[k, R_T], finite[k], energy[k], limit[k], residual[k])

    def check(self, snap: Snapshot) -> None:
        values = np.concatenate((snap.q, snap.qd, snap.x, snap.R.ravel(), snap.u, snap.f, (snap.energy,)))
        if np.any(snap.push != 0.0):
            self.reference, limit = None, np.inf
        else:
            self.reference = snap.energy if self.reference is None else self.reference
            limit = self.GROWTH * max(self.reference, 0.0) + self.MARGIN
        residual = np.nan if snap.constraint_residual is None else snap.constraint_residual
        finite = bool(np.isfinite(values).all())
        if not finite or snap.energy > limit or residual > self.MAX_RESIDUAL:
            raise SimulationDiverged(self._reason(snap.t, finite, snap.energy, limit, residual))

    def _reason(self, t: float, finite: bool, energy: float, limit: float, residual: float) -> str:
        if not finite:
            return f"t = {t:.4f} s: a non-finite value in the state (NaN/Inf)"
        if energy > limit:
            return f"t = {t:.4f} s: the energy grows without bound ({energy:.3g} J > {limit:.3g} J)"
        return f"t = {t:.4f} s: constraint residual {residual:.2e} > {self.MAX_RESIDUAL:.0e}"


class DropMonitor:
    """Says, once, that the object left the grasp: no finger has touched it for LOST_S.

    A physical event, reported as that and not as a crash: in MuJoCo the contacts are gone; in
    the paper's model (whose rolling constraints keep every tip on its face) every normal force
    has been <= 0, so a real hand would have let go."""

    LOST_S = 0.05
    SETTLE_S = 0.05  # the first 50 ms are the grasp settling (the thumb starts at 0.2 mm)

    def __init__(self) -> None:
        self.since: float | None = None
        self.dropped_at: float | None = None

    def update(self, snap: Snapshot) -> str | None:
        """The event's sentence when the object has just been dropped, else None."""
        return self._step(snap.t, bool(np.any(snap.in_contact & (snap.f > 0.0))))

    def update_rows(self, rows: np.ndarray) -> tuple[int, str | None]:
        """update() for a block of flat sample rows: (the row it happened at, or len(rows); the sentence)."""
        held = ((rows[:, ROW["in_contact"]] > 0.5) & (rows[:, ROW["f"]] > 0.0)).any(axis=1)
        for k in range(len(rows)):
            event = self._step(float(rows[k, R_T]), bool(held[k]))
            if event:
                return k, event
        return len(rows), None

    def _step(self, t: float, held: bool) -> str | None:
        if t < self.SETTLE_S or held:
            self.since = None
            return None
        if self.since is None:
            self.since = t
        if self.dropped_at is None and t - self.since >= self.LOST_S - 1e-9:
            self.dropped_at = t
            return (f"t = {t:.3f} s: object dropped (no finger has held it for {self.LOST_S * 1e3:.0f} ms, "
                    f"since t = {self.since:.3f} s)")  # fmt: skip
        return None


class Backend(ABC):
    """What the CLI and the web app need of a simulation.

    mjcf: the hand + object model (the controller's own model of the hand is read from it too);
    dt: physics step [s]; control_every: the controller runs every this many physics steps and
    its torque is held in between (the joint damping and the contact law act at the physics rate).
    """

    name: str
    DEFAULT_DT: float
    MAX_DT: float

    def __init__(self, mjcf: Path | str = HAND_XML, dt: float | None = None, control_every: int = 1,
                 gains: Gains | None = None, terms: Terms | None = None) -> None:  # fmt: skip
        self.mjcf = Path(mjcf)
        self.dt = float(self.DEFAULT_DT if dt is None else dt)
        if not (0.0 < self.dt <= self.MAX_DT):
            raise ConfigError(f"dt must lie in (0, {self.MAX_DT:g}] s for the {self.name} backend, got {dt!r} "
                              f"(the default {self.DEFAULT_DT:g} s is stable)")  # fmt: skip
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
        self.push_params = new_push()  # read by the compiled step (sim/push.py)
        self.push = np.zeros(6)  # the wrench of the last step (the samples report it)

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

    # -- pushes the controller cannot see (sim/push.py) --------------------------------------------
    def set_push_wrench(self, wrench) -> None:
        """The constant part of the push: force [N] and torque [N m], world frame, at the centre of mass."""
        wrench = np.asarray(wrench, dtype=float)
        if wrench.shape != (6,) or not np.all(np.isfinite(wrench)):
            raise ConfigError(f"a push wrench is 6 finite numbers, got {wrench.tolist()}")
        if np.array_equal(self.push_params[P_WRENCH : P_WRENCH + 6], wrench):
            return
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

    def checked_snapshot(self) -> Snapshot:
        """snapshot(), passed through the watchdog (raises SimulationDiverged)."""
        snap = self.snapshot()
        self.watchdog.check(snap)
        return snap

    # A change of target, gains or switches takes effect at once: the controller is evaluated
    # again, so the torque of the next step and the potential the next snapshot reports belong
    # to the new settings (the watchdog re-bases on that snapshot).
    def set_targets(self, targets: Targets) -> None:
        self.targets = targets
        self._settings_changed()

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
        """The scenario's gains, terms (if it sets them) and gravity, then its initial posture (a
        sim.scenario.Scenario)."""
        self.set_gains(scenario.gains)
        if scenario.terms is not None:
            self.set_terms(scenario.terms)
        self.set_gravity(scenario.gravity_vector)
        self.push_params[:] = new_push()
        self.reset(scenario.keyframe)

    def _init_grasp_frame(self, q: np.ndarray) -> None:
        x0 = self.controller.kinematics.tips(q).x0
        self.grasp_frame = (virtual_position(x0), virtual_frame(x0).r)
        self.targets = Targets(*self.grasp_frame)
        self.watchdog.rebase()
