"""Why the virtual frame leaves the object, from the truth; and the blind observer's knowledge per backend.

In the object's frame the fingertip centres are c_j = R^T (x_0j - x) and, on face j (object axis
nbar_j, tangents e_1, e_2),

    c_j(t) = c_j(0) + roll_j,1 e_1 + roll_j,2 e_2 - (Delta r_j(t) - Delta r_j(0)) nbar_j

roll_j: the contact point's displacement over its face since the grasp (rolling plus any slip).
The virtual frame relative to the object is V = R^T R~ = frame(c_1, c_2, c_3) (19)-(21), and the
mismatch is the turn V V(0)^T (its angle is mismatch_angle_deg of sim/mismatch.py). Finger j's
share: the frame with only c_j moved, V_j V(0)^T, its rotation vector along the mismatch's axis;
"together" is what the shares do not add up to (docs/derivations.md, Explaining the mismatch).
"""

from __future__ import annotations

import numpy as np

from blindgrasp.control.kinematics import HandKinematics
from blindgrasp.control.observer import BlindObserver, Declared
from blindgrasp.control.rotations import rotation_angle_deg, rotation_vector
from blindgrasp.control.virtual_frame import frame_axes
from blindgrasp.sim.backends.fingertip import CONTACT_DEPTH, FACE_AXIS, FACE_SIGN, TANGENTS
from blindgrasp.sim.backends.paper import read_object

ERROR_FROM_S = 0.1  # observer_angle_error_max_deg is taken after this much of the run


def declared_knowledge(backend: str, radii: np.ndarray, mjcf, x0: np.ndarray, R0: np.ndarray) -> Declared:
    """What the observer may know on `backend`: the radii, the faces, the object's half-extents
    and inertia (read from the model) and its pose at the grasp x0, R0."""
    _, inertia, half = read_object(mjcf)
    faces = FACE_AXIS.astype(np.int64), FACE_SIGN.astype(float), TANGENTS.astype(np.int64)
    return Declared(
        np.asarray(radii, dtype=float),
        half,
        *faces,
        CONTACT_DEPTH[backend],
        np.asarray(x0, dtype=float),
        np.asarray(R0, dtype=float),
        inertia,
    )


def observer_for(backend, x0: np.ndarray, R0: np.ndarray, dt: float) -> BlindObserver:
    """The observer of a backend's run (its controller's hand model), started from x0, R0 at the grasp."""
    kinematics: HandKinematics = backend.controller.kinematics
    return BlindObserver(kinematics, declared_knowledge(backend.name, backend.radii, backend.mjcf, x0, R0), dt)


def object_frame_tips_start(data: dict) -> np.ndarray:
    """(3, 3) the tip centres in the object's frame at the first sample."""
    return tips_in_object(data["x0"][0], data["x"][0], data["R"][0])


def object_frame_tips_end(data: dict) -> np.ndarray:
    """(3, 3) the tip centres in the object's frame at the last sample."""
    return tips_in_object(data["x0"][-1], data["x"][-1], data["R"][-1])


def object_frame_tips(data: dict) -> np.ndarray:
    """c_j = R^T (x_0j - x): (n, 3, 3) the tip centres in the object's frame."""
    x0 = data["x0"] if "x0" in data else None
    if x0 is None:
        raise KeyError("the explanation needs the recorded tip centres x0")
    return tips_in_object(x0, data["x"], data["R"])


def tips_in_object(x0: np.ndarray, x: np.ndarray, R: np.ndarray) -> np.ndarray:
    """c_j = R^T (x_0j - x) of one sample (x0 (3, 3), x (3,), R (3, 3)) or many (a leading n)."""
    x0, x, R = np.asarray(x0, dtype=float), np.asarray(x, dtype=float), np.asarray(R, dtype=float)
    return np.einsum("...ik,...ji->...jk", R, x0 - x[..., None, :])


def roll(data: dict) -> np.ndarray:
    """(n, 3, 2) each contact point's displacement over its face since the grasp, in the face's
    tangent axes (TANGENTS) [m]: the tip centre's tangential move in the object's frame, which is
    the contact point's (the contact point is c_j - rho_j nbar_j, nbar_j fixed in the object)."""
    c = object_frame_tips(data)
    return roll_since(c, c[0])


def roll_since(c: np.ndarray, c_grasp: np.ndarray) -> np.ndarray:
    """(..., 3, 2) the tangential move of the tip centres c (one sample (3, 3) or many) since
    c_grasp, in each face's tangent axes [m]: roll_j."""
    moved = np.asarray(c, dtype=float) - c_grasp
    return np.stack([moved[..., j, TANGENTS[j]] for j in range(3)], axis=-2)


def _frame(c: np.ndarray) -> np.ndarray:
    r, *_, ok = frame_axes(np.ascontiguousarray(c))
    return r if ok else np.full((3, 3), np.nan)


def shares(data: dict) -> dict[str, np.ndarray]:
    """The mismatch and each finger's share of it over time: 'angle' (n,) [deg], 'axis' (n, 3)
    (object frame, unit), 'share' (n, 3) [deg] (signed, along that axis), 'together' (n,) [deg]."""
    c = object_frame_tips(data)
    each = [shares_since(c[k], c[0]) for k in range(len(c))]
    return {key: np.array([e[key] for e in each]) for key in ("angle", "axis", "share", "together")}


def shares_since(c: np.ndarray, c_grasp: np.ndarray) -> dict:
    """One sample's mismatch and shares (the module docstring): 'angle' [deg], 'axis' (3,),
    'share' (3,) [deg], 'together' [deg], from its tip centres c and those at the grasp (3, 3)."""
    c, c_grasp = np.asarray(c, dtype=float), np.asarray(c_grasp, dtype=float)
    v0 = _frame(c_grasp)
    turn = _frame(c) @ v0.T
    w = rotation_vector(turn)
    angle = rotation_angle_deg(turn)
    norm = float(np.linalg.norm(w))
    axis = w / norm if norm > 1e-12 else np.array([0.0, 0.0, 1.0])
    share = np.zeros(3)
    for j in range(3):
        moved = c_grasp.copy()
        moved[j] = c[j]
        share[j] = np.degrees(rotation_vector(_frame(moved) @ v0.T) @ axis)
    return {"angle": angle, "axis": axis, "share": share, "together": angle - share.sum()}


def observer_errors(data: dict) -> tuple[np.ndarray, np.ndarray]:
    """(n,) angle [deg] of R_est against R, (n,) |x_est - x| [m]."""
    angle = rotation_angle_deg(data["R_est"] @ np.swapaxes(data["R"], -1, -2))
    return np.atleast_1d(angle), np.linalg.norm(data["x_est"] - data["x"], axis=-1)


def predicted_mismatch_deg(data: dict) -> float:
    """The mismatch angle at the end as the observer sees it: the virtual frame against the
    estimated object, relative to the grasp (what rolling without slip explains)."""
    x_est, R_est, x0 = data["x_est"], data["R_est"], data["x0"]
    c_end = R_est[-1].T @ (x0[-1] - x_est[-1]).T
    c_start = R_est[0].T @ (x0[0] - x_est[0]).T
    return float(rotation_angle_deg(_frame(c_end.T) @ _frame(c_start.T).T))


def object_targets(data: dict) -> tuple[np.ndarray, np.ndarray]:
    """x_obj_d, R_obj_d at the end with the paper's steering: the object is asked to make the moves
    asked of the virtual frame, x(0) + (x_d - x_M(0)) and Q R(0) with Q = R~_d R~(0)^T."""
    x_obj_d = data["x"][0] + data["x_d"][-1] - data["x_m"][0]
    Q = data["r_d"][-1] @ data["r_virtual"][0].T
    return x_obj_d, Q @ data["R"][0]


def object_goal_of(x_d, r_d, grasp) -> tuple[np.ndarray, np.ndarray]:
    """x_obj_d, R_obj_d of the set-points x_d, R~_d (one (3,), (3, 3) or many, a leading n) against
    the grasp-time sample `grasp` (a Snapshot: x, R, x_m, r_virtual): the object asked for the moves
    asked of the virtual frame (control/steer.py), x(0) + (x_d - x_M(0)) and R~_d R~(0)^T R(0)."""
    x_d, r_d = np.asarray(x_d, dtype=float), np.asarray(r_d, dtype=float)
    return grasp.x + (x_d - grasp.x_m), r_d @ (grasp.r_virtual.T @ grasp.R)


def object_error(x, R, x_d, r_d, grasp) -> tuple[np.ndarray | float, np.ndarray | float]:
    """The object against its set-point (object_goal_of): the angle [deg] and the distance [m], of
    one sample or many (a leading n); at a run's end they are the summary's object_angle_error_deg
    and object_position_error_m."""
    x_obj_d, R_obj_d = object_goal_of(x_d, r_d, grasp)
    angle = rotation_angle_deg(np.asarray(R, dtype=float) @ np.swapaxes(R_obj_d, -1, -2))
    distance = np.linalg.norm(np.asarray(x, dtype=float) - x_obj_d, axis=-1)
    return angle, (float(distance) if np.ndim(distance) == 0 else distance)


def summary_values(data: dict, mismatch_deg: float) -> dict:
    """The summary keys of the explanation and the observer (sim/run.py SUMMARY_KEYS)."""
    t = data["t"]
    err_deg, err_m = observer_errors(data)
    late = t - t[0] >= ERROR_FROM_S
    x_obj_d, R_obj_d = object_targets(data)
    rolled = np.linalg.norm(data["roll"][-1], axis=1)
    return {
        "observer_angle_error_deg": float(err_deg[-1]),
        "observer_angle_error_max_deg": float(err_deg[late].max()) if late.any() else None,
        "observer_position_error_m": float(err_m[-1]),
        "object_angle_error_deg": float(rotation_angle_deg(data["R"][-1] @ R_obj_d.T)),
        "object_position_error_m": float(np.linalg.norm(data["x"][-1] - x_obj_d)),
        "slip_angle_share_deg": float(mismatch_deg - predicted_mismatch_deg(data)),
        "roll_m": [float(v) for v in rolled],
        "slip_m": [float(v) for v in data["slip"][-1]],
        # Each finger's share of the true-vs-virtual angle at the end [deg] (signed, along its axis).
        "share_deg": [
            float(v) for v in shares_since(object_frame_tips_end(data), object_frame_tips_start(data))["share"]
        ],
    }


def explain_snapshot(snap, grasp) -> dict:
    """The explanation of one instant against the sample at the grasp (both Snapshots): 'roll'
    (3, 2) [m] and 'rolled' (3,) |roll_j| [m], 'slip' (3,) [m] (Snapshot.slip, since the run's
    start), and 'angle', 'axis', 'share' (3,), 'together' [deg] of shares_since."""
    c, c_grasp = tips_in_object(snap.x0, snap.x, snap.R), tips_in_object(grasp.x0, grasp.x, grasp.R)
    rolled = roll_since(c, c_grasp)
    return {
        "roll": rolled,
        "rolled": np.linalg.norm(rolled, axis=-1),
        "slip": np.asarray(snap.slip, dtype=float),
        **shares_since(c, c_grasp),
    }


def roll_vectors(roll_m: np.ndarray) -> np.ndarray:
    """(3, 3) each finger's roll (3, 2) as a vector in the object's frame (along its face's tangents)."""
    out = np.zeros((3, 3))
    for j in range(3):
        out[j, TANGENTS[j]] = roll_m[j]
    return out
