"""The soft fingertip on a face of the cuboid: deformation (8), normal force (9), torsion (10).

The one home of the contact law: the MuJoCo backend, the paper backend and the squeeze test
all take it from here (docs/derivations.md derives each line).

    Delta r_i = (r_i + D_i) + r_X^T (x - x_0i)     index on the +X face            (8)
    Delta r_m = (r_m + W_m) + r_Y^T (x - x_0m)     middle on the +Y face
    Delta r_t = (r_t + W_t) - r_Y^T (x - x_0t)     thumb on the -Y face
    f_j = k_f Delta r_j |Delta r_j| + b_f,j d(Delta r_j)/dt,                        (9)
    b_f,j = 1000 pi (2 r_j Delta r_j - Delta r_j^2) / (2 r_j)   [N s/m]
    b_j = 10 pi (2 r_j Delta r_j - Delta r_j^2)                 [N m s]             (10)

pi (2 r Delta r - Delta r^2) is the area of the contact patch. k_f Delta r |Delta r| (not
k_f Delta r^2) makes a detachment show as a negative force, which a run reports.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
from numba import njit

from blindgrasp.control.kinematics import FINGERS
from blindgrasp.sim.backends.checks import ModelError

K_F = 3.0e4  # N/m^2, the fingertip stiffness of (9) (Table I)
B_F_SCALE = 1000.0 * np.pi  # N s/m^3: b_f = B_F_SCALE (2 r dr - dr^2) / (2 r)   (9)
B_T_SCALE = 10.0 * np.pi  # N s/m: b_j = B_T_SCALE (2 r dr - dr^2)                (10)
FACE_AXIS = np.array([0, 1, 1])  # the object axis normal to each finger's face: X, Y, Y (8)
FACE_SIGN = np.array([1.0, 1.0, -1.0])  # +X, +Y, -Y
TANGENTS = np.array([[1, 2], [0, 2], [0, 2]])  # the object axes spanning each finger's face
# Where each backend's no-slip point lies between the tip centre and its deformed surface, for the
# blind observer (control/observer.py): rho_j = r_j - CONTACT_DEPTH Delta r_j. The paper's rolling
# constraints hold at the deformed surface; MuJoCo puts a contact halfway into the penetration
# (mjContact.pos, "midpoint between geoms") and its friction holds the tangential velocity there
# (docs/derivations.md, The observer).
CONTACT_DEPTH = {"paper": 1.0, "mujoco": 0.5}
# Whether a backend's contacts can slip, for the forces observer (control/force_observer.py): MuJoCo's
# friction holds a tip only inside its cone; the paper's rolling constraints hold any tangential load.
CAN_SLIP = {"paper": False, "mujoco": True}


def pair_friction(mjcf) -> np.ndarray:
    """(3,) the sliding friction mu of each fingertip's contact pair (contact_index, _middle, _thumb):
    the one home of mu, model knowledge the forces observer declares (and MuJoCo's cone)."""
    pairs = {p.get("name"): p for p in ET.parse(mjcf).getroot().iter("pair")}
    mu = []
    for finger in FINGERS:
        pair = pairs.get(f"contact_{finger}")
        if pair is None or pair.get("friction") is None:
            raise ModelError(f"{mjcf}: no contact pair contact_{finger} with a friction")
        mu.append(float(pair.get("friction").split()[0]))
    return np.array(mu)


@njit(cache=True)
def face_geometry(x0: np.ndarray, x: np.ndarray, R: np.ndarray, radii: np.ndarray, half_size: np.ndarray):
    """Delta r_j (8), the outward face normals n_j (rows) and the contact centres
    p_j = x_0j - (r_j - Delta r_j) n_j (face_geometry_into, with its arrays made here)."""
    dr = np.empty(3)
    normals = np.empty((3, 3))
    points = np.empty((3, 3))
    face_geometry_into(dr, normals, points, x0, x, R, radii, half_size)
    return dr, normals, points


@njit(cache=True)
def face_geometry_into(dr, normals, points, x0, x, R, radii, half_size) -> None:
    """Delta r_j (8) into dr (3,), the outward face normals n_j into the rows of normals (3, 3) and
    the contact centres p_j = x_0j - (r_j - Delta r_j) n_j into points (3, 3), from the tip centres
    x0 (3, 3) and the object pose."""
    for j in range(3):
        axis = FACE_AXIS[j]
        gap = 0.0
        for i in range(3):
            normals[j, i] = R[i, axis] * FACE_SIGN[j]
            gap += normals[j, i] * (x0[j, i] - x[i])
        dr[j] = radii[j] + half_size[axis] - gap
        for i in range(3):
            points[j, i] = x0[j, i] - (radii[j] - dr[j]) * normals[j, i]


@njit(cache=True)
def patch_area_over_pi(dr, radius):
    """(2 r dr - dr^2): the contact patch's area / pi, zero when the tip does not touch."""
    return np.maximum(2.0 * radius * dr - dr * dr, 0.0)


@njit(cache=True)
def normal_damping(dr, radius):
    """b_f = 1000 pi (2 r dr - dr^2) / (2 r) [N s/m] of (9)."""
    return B_F_SCALE * patch_area_over_pi(dr, radius) / (2.0 * radius)


@njit(cache=True)
def normal_force(dr, dr_dot, radius):
    """f = k_f dr |dr| + b_f d(dr)/dt (9): negative when the tip would let go."""
    return K_F * dr * np.abs(dr) + normal_damping(dr, radius) * dr_dot


@njit(cache=True)
def torsion_damping(dr, radius):
    """b_j = 10 pi (2 r dr - dr^2) [N m s] of (10), about the face normal."""
    return B_T_SCALE * patch_area_over_pi(dr, radius)


@njit(cache=True)
def elastic_energy(dr: np.ndarray, bilateral: bool) -> float:
    """The energy stored by (9)'s spring, k_f |dr|^3 / 3 per finger.

    bilateral: the paper's model, whose rolling constraint keeps the tip on its face, so the law
    also pulls (dr < 0). MuJoCo's contact only pushes: a tip off its face stores nothing."""
    total = 0.0
    for j in range(dr.shape[0]):
        d = dr[j] if bilateral or dr[j] > 0.0 else 0.0
        total += K_F * abs(d) ** 3 / 3.0
    return total
