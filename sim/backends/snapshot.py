"""The state snapshot both backends return, and its flat sample row.

A Snapshot holds what the controller computed (from q and q_dot alone) beside the truth
(object pose, contacts), which is never fed back to the controller: the truth is for display
and logging only. Both backends' compiled samples write the same flat row (ROW), so a run, the
app's history and the export all read one layout.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from blindgrasp.control.force_observer import felt_into
from blindgrasp.control.observer import estimate_into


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
    # The blind observer's estimate of the object's pose (control/observer.py, from q and q_dot
    # only, stepped each control step inside the backend's kernel); NaN before it starts.
    x_est: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # (3,)
    R_est: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))  # (3, 3)
    # The forces observer (control/force_observer.py, from q, q_dot and u only, stepped with the
    # blind observer): each tip's contact force in its face's axes (normal, tangent 1, tangent 2 of
    # TANGENTS) [N], estimated (in the estimated face's axes; NaN while it is off) and true (MuJoCo's
    # contact force, the paper's f_j and multipliers); the cone use |f_t| / (mu f_n) and the slip
    # flags of the estimate; the reflex's factor on the squeeze's f_d (1 when it is off).
    f_est: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))  # (3, 3) [finger, n/t1/t2]
    f_true: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # (3, 3)
    cone_use: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # (3,)
    slip_flag: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) 1.0 while flagged
    squeeze: float = 1.0


# Every array of a Snapshot: name -> per-sample shape, in the order of a flat sample row (what
# the compiled sample functions of the backends write, ROW[name] its slice; ROW_WIDTH floats).
SNAPSHOT_COLUMNS: dict[str, tuple[int, ...]] = {
    "t": (),
    "q": (13,),
    "qd": (13,),
    "u": (13,),
    "tip_forces": (3, 3, 3),
    "x0": (3, 3),
    "x_m": (3,),
    "r_virtual": (3, 3),
    "x_d": (3,),
    "r_d": (3, 3),
    "x": (3,),
    "R": (3, 3),
    "v": (3,),
    "omega": (3,),
    "f": (3,),
    "dr": (3,),
    "contact_point": (3, 3),
    "contact_normal": (3, 3),
    "in_contact": (3,),
    "slip": (3,),
    "energy": (),
    "constraint_residual": (),
    "multipliers": (6,),
    "push": (6,),
    "x_est": (3,),
    "R_est": (3, 3),
    "f_est": (3, 3),
    "f_true": (3, 3),
    "cone_use": (3,),
    "slip_flag": (3,),
    "squeeze": (),
}
ROW: dict[str, slice] = {}
_at = 0
for _name, _shape in SNAPSHOT_COLUMNS.items():
    ROW[_name] = slice(_at, _at + int(np.prod(_shape)) if _shape else _at + 1)
    _at = ROW[_name].stop
ROW_WIDTH = _at
# The offsets as plain ints, for the compiled sample functions.
(
    R_T,
    R_Q,
    R_QD,
    R_U,
    R_TIP_FORCES,
    R_X0,
    R_X_M,
    R_R_VIRTUAL,
    R_X_D,
    R_R_D,
    R_X,
    R_R,
    R_V,
    R_OMEGA,
    R_F,
    R_DR,
    R_CONTACT_POINT,
    R_CONTACT_NORMAL,
    R_IN_CONTACT,
    R_SLIP,
    R_ENERGY,
    R_RESIDUAL,
    R_MULTIPLIERS,
    R_PUSH,
    R_X_EST,
    R_R_EST,
    R_F_EST,
    R_F_TRUE,
    R_CONE_USE,
    R_SLIP_FLAG,
    R_SQUEEZE,
) = (ROW[k].start for k in SNAPSHOT_COLUMNS)
assert R_R_EST == R_X_EST + 3, "estimate_into writes x_est and R_est as one run of 12"


@njit(cache=True, inline="always")  # inlined into the samples (a call per row costs)
def object_energy(kinetic, potential, x, v, w_body, mass, inertia, gravity):
    """kinetic and potential with the object's added: its kinetic energy (v world frame, w_body
    its own) and its gravity potential."""
    for i in range(3):
        kinetic += 0.5 * (mass * v[i] ** 2 + inertia[i] * w_body[i] ** 2)
        potential -= mass * gravity[i] * x[i]
    return kinetic, potential


@njit(cache=True, inline="always")
def write_row(
    row,
    t,
    q,
    qd,
    out_torques,
    out_forces,
    x0,
    out_frame,
    target,
    x,
    R,
    v,
    w_body,
    f,
    dr,
    in_contact,
    slip,
    points,
    normals,
    energy,
    residual,
    multipliers,
    push,
    observer,
    f_true,
    felt,
):
    """One flat sample row in the order of SNAPSHOT_COLUMNS: both backends' compiled samples end
    here. out_* are the controller's last outputs (torques, forces, x_M / x_M_dot / R~); omega is
    written in the world frame from the body-frame w_body; observer is the blind observer's state
    (control/observer.py), whose x and R follow each other in the row as in the state; f_true (3, 3)
    the true contact forces in the faces' axes, felt the forces observer's state
    (control/force_observer.py)."""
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
    estimate_into(row, R_X_EST, observer)
    row[R_F_TRUE : R_F_TRUE + 9] = f_true.ravel()
    felt_into(row, R_F_EST, R_CONE_USE, R_SLIP_FLAG, R_SQUEEZE, felt)


def snapshot_from_flat(row: np.ndarray) -> Snapshot:
    """The Snapshot of a flat sample row (NaN residual and multipliers: the backend has none). Its
    arrays are views of one copy of the row (one copy, not one per array: the app makes a
    snapshot every 10 ms of simulated time)."""
    row = np.array(row, dtype=float)
    return Snapshot(**{name: _column(row, name) for name in SNAPSHOT_COLUMNS})


# The fields a backend without them gives as NaN, which a Snapshot has as None (and a recording as NaN).
OPTIONAL_COLUMNS = ("constraint_residual", "multipliers")


def _column(row: np.ndarray, name: str):
    """A Snapshot's field `name` from a flat row: a float, or a view of the row in its shape;
    None for a residual or multipliers not all finite; in_contact as booleans."""
    value = row[ROW[name]]
    if name in OPTIONAL_COLUMNS and not np.all(np.isfinite(value)):
        return None
    if name == "in_contact":
        return value > 0.5
    shape = SNAPSHOT_COLUMNS[name]
    return float(value[0]) if not shape else value.reshape(shape)


class FlatSnapshots(Mapping):
    """Each model's Snapshot of its flat sample row, made when it is first read. The app takes a
    row about a thousand times a wall second at its fastest and draws some 50 of them: most rows
    are only checked and recorded, as rows. `value` reads one number or array of a row without
    making the snapshot."""

    def __init__(self, rows: dict[str, np.ndarray]) -> None:
        self.rows = rows
        self._made: dict[str, Snapshot] = {}

    def __getitem__(self, name: str) -> Snapshot:
        snap = self._made.get(name)
        if snap is None:
            snap = self._made[name] = snapshot_from_flat(self.rows[name])
        return snap

    def __iter__(self) -> Iterator[str]:
        return iter(self.rows)

    def __len__(self) -> int:
        return len(self.rows)

    def __contains__(self, name: object) -> bool:  # (Mapping's would make the snapshot)
        return name in self.rows

    def value(self, name: str, column: str):
        """Field `column` of model `name`'s snapshot, read from its row (a view, not a copy)."""
        snap = self._made.get(name)
        return _column(self.rows[name], column) if snap is None else getattr(snap, column)


def snapshot_row(snap: Snapshot) -> np.ndarray:
    """The flat sample row of a Snapshot (the inverse of snapshot_from_flat; None is NaN)."""
    row = np.empty(ROW_WIDTH)
    for name in SNAPSHOT_COLUMNS:
        value = getattr(snap, name)
        row[ROW[name]] = np.nan if value is None else np.ravel(value)
    return row
