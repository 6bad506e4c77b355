"""Fingertip centres x_0j and their Jacobians J_0j, J_Omega_j from the MJCF, via Pinocchio.

The controller's model of the hand is the hand alone: the first body under <worldbody> of
assets/hand.xml (Pinocchio's MJCF parser reads that body only). The object is not in it.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numba import njit

from control.errors import BlindgraspError
from control.paths import HAND_XML

FINGERS = ("index", "middle", "thumb")
N_JOINTS = (4, 4, 5)
NQ = sum(N_JOINTS)
# The joint slice of each finger in the 13-vector q (index, middle, thumb).
FINGER_SLICES = tuple(slice(sum(N_JOINTS[:j]), sum(N_JOINTS[: j + 1])) for j in range(3))
TIP_SITES = tuple(f"tip_{name}" for name in FINGERS)
TIP_GEOMS = tuple(f"tip_{name}_geom" for name in FINGERS)
FINGER_OF_JOINT = np.repeat(np.arange(3), N_JOINTS)  # (13,) finger index of each joint


@njit(cache=True)
def point_jacobians(j_world: np.ndarray, x0: np.ndarray, finger_of_joint: np.ndarray) -> np.ndarray:
    """Stacked J_0j (9, 13) from Pinocchio's WORLD joint Jacobian (6, 13) and the tips x0 (3, 3).

    A WORLD column k is the twist (v, w) of joint k's body at the world origin, so the velocity
    of tip p is v + w x p; columns of the other fingers stay zero (each finger is its own chain).
    """
    jac = np.zeros((9, j_world.shape[1]))
    for k in range(j_world.shape[1]):
        j = finger_of_joint[k]
        p = x0[j]
        w0, w1, w2 = j_world[3, k], j_world[4, k], j_world[5, k]
        jac[3 * j, k] = j_world[0, k] + w1 * p[2] - w2 * p[1]
        jac[3 * j + 1, k] = j_world[1, k] + w2 * p[0] - w0 * p[2]
        jac[3 * j + 2, k] = j_world[2, k] + w0 * p[1] - w1 * p[0]
    return jac


def hand_only_mjcf(path: Path) -> ET.Element:
    """The MJCF with only the hand: no keyframe (it also sets the object), no contact pairs."""
    root = ET.parse(path).getroot()
    for tag in ("keyframe", "contact", "actuator"):
        for elem in root.findall(tag):
            root.remove(elem)
    worldbody = root.find("worldbody")
    bodies = worldbody.findall("body")
    if not bodies or bodies[0].get("name") != "hand":
        raise BlindgraspError(f"{path}: the first body under <worldbody> must be 'hand'")
    for body in bodies[1:]:
        worldbody.remove(body)
    return root


def tip_radii(path: Path) -> np.ndarray:
    """r_j of each fingertip sphere, read from the tip geoms of the MJCF."""
    root = ET.parse(path).getroot()
    sizes = {}
    defaults = {d.get("class"): d.find("geom") for d in root.iter("default") if d.get("class")}
    for geom in root.iter("geom"):
        if geom.get("name") in TIP_GEOMS:
            size = geom.get("size") or defaults[geom.get("class")].get("size")
            sizes[geom.get("name")] = float(size.split()[0])
    return np.array([sizes[g] for g in TIP_GEOMS])


@dataclass(frozen=True)
class TipState:
    """Fingertip centres and Jacobians, fingers stacked in the order index, middle, thumb.

    x0: (3, 3), row j is x_0j. jac: (9, 13), rows 3j:3j+3 are J_0j placed in the columns of
    finger j (zero elsewhere), so that u = jac.T @ F.reshape(9) for fingertip forces F (3, 3).
    """

    x0: np.ndarray  # (3, 3)
    jac: np.ndarray  # (9, 13)


class HandKinematics:
    """Forward kinematics of the three fingers (Pinocchio model built from the MJCF)."""

    def __init__(self, mjcf: Path | str = HAND_XML) -> None:
        mjcf = Path(mjcf)
        root = hand_only_mjcf(mjcf)
        with tempfile.TemporaryDirectory() as tmp:
            hand_path = os.path.join(tmp, "hand_only.xml")
            ET.ElementTree(root).write(hand_path)
            self.model = pin.buildModelFromMJCF(hand_path)
        if self.model.nq != NQ or self.model.nv != NQ:
            raise BlindgraspError(f"{mjcf}: expected {NQ} hand joints, Pinocchio found {self.model.nq}")
        self.data = self.model.createData()
        self.frame_ids = tuple(self.model.getFrameId(s) for s in TIP_SITES)
        for site, fid in zip(TIP_SITES, self.frame_ids, strict=True):
            if fid >= len(self.model.frames):
                raise BlindgraspError(f"{mjcf}: no site named {site}")
        self.radii = tip_radii(mjcf)  # (3,)
        self.joint_names = tuple(self.model.names[1:])

    def world_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x0 (3, 3) and Pinocchio's WORLD joint Jacobian (6, 13) at q: the controller's inputs.

        The Jacobian is a view of Pinocchio's buffer, valid until the next call: copy to keep it.
        """
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        f0, f1, f2 = self.frame_ids
        x0 = np.array(
            (
                pin.updateFramePlacement(model, data, f0).translation,
                pin.updateFramePlacement(model, data, f1).translation,
                pin.updateFramePlacement(model, data, f2).translation,
            )
        )
        return x0, data.J

    def tips(self, q: np.ndarray) -> TipState:
        """x_0j and J_0j (world-aligned, linear part) for all fingers at joint angles q (13,)."""
        x0, j_world = self.world_jacobian(q)
        return TipState(x0=x0, jac=point_jacobians(j_world.copy(), x0, FINGER_OF_JOINT))

    def tip_jacobians(self, q: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
        """x0 (3, 3), and per finger J_0j (3, n_j) and J_Omega_j (3, n_j) in the world frame.

        J_Omega_j maps q_dot_j to the angular velocity of the fingertip (needed by the rolling
        constraints (1)-(7)); both are columns of finger j only.
        """
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        x0 = np.array([data.oMf[fid].translation for fid in self.frame_ids])
        j_lin, j_ang = [], []
        for fid, sl in zip(self.frame_ids, FINGER_SLICES, strict=True):
            full = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            j_lin.append(full[:3, sl].copy())
            j_ang.append(full[3:, sl].copy())
        return x0, j_lin, j_ang
