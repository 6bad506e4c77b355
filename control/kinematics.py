"""Fingertip centres x_0j and their Jacobians J_0j, J_Omega_j: Pinocchio's model, compiled evaluation.

The controller's model of the hand is the hand alone: the first body under <worldbody> of
assets/hand.xml (Pinocchio's MJCF parser reads that body only). The object is not in it.

Pinocchio builds the model and stays the reference implementation (the tests compare against it
to 1e-12). The evaluation that runs in every physics step is a compiled pass over the same
serial chains, read once from Pinocchio's model into a `HandChain` of plain arrays: a Pinocchio
call per step would cost more than the physics step itself.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numba import njit

from blindgrasp.control.errors import BlindgraspError
from blindgrasp.control.paths import HAND_XML

FINGERS = ("index", "middle", "thumb")
N_JOINTS = (4, 4, 5)
NQ = sum(N_JOINTS)
# The joint slice of each finger in the 13-vector q (index, middle, thumb).
FINGER_SLICES = tuple(slice(sum(N_JOINTS[:j]), sum(N_JOINTS[: j + 1])) for j in range(3))
TIP_SITES = tuple(f"tip_{name}" for name in FINGERS)
TIP_GEOMS = tuple(f"tip_{name}_geom" for name in FINGERS)
FINGER_OF_JOINT = np.repeat(np.arange(3), N_JOINTS)  # (13,) finger index of each joint
_AXIS_OF_JOINT_TYPE = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
}


class HandChain(NamedTuple):
    """The hand's serial chains as arrays (joints in the order of q; frames as Pinocchio's).

    Joint i turns about `axis[i]` (its own frame) and sits at `placement` from its parent joint's
    frame; the tip of finger j is `tip_pos[j]` in the frame of joint `tip_joint[j]`. The inertial
    part (mass, centre of mass `lever` and `inertia` about it, in the joint's frame) is the
    body that joint i moves, for the dynamics of the paper backend.
    """

    parent: np.ndarray  # (13,) int, -1 for a joint on the palm
    placement_rot: np.ndarray  # (13, 3, 3)
    placement_pos: np.ndarray  # (13, 3)
    axis: np.ndarray  # (13, 3) unit
    tip_joint: np.ndarray  # (3,) int
    tip_pos: np.ndarray  # (3, 3)
    mass: np.ndarray  # (13,)
    lever: np.ndarray  # (13, 3)
    inertia: np.ndarray  # (13, 3, 3)


class Tips(NamedTuple):
    """The joint frames and the fingertips at one q, as the compiled kernels keep them (tips_into):
    scratch arrays, written at a control step before they are read, never state."""

    rot: np.ndarray  # (13, 3, 3) the joint frames (joint_frames_into)
    pos: np.ndarray  # (13, 3)
    work: np.ndarray  # (2, 3, 3) joint_frames_into's scratch
    x0: np.ndarray  # (3, 3) the tip centres (tips_of_frames_into)
    jl: np.ndarray  # (9, 13) the stacked J_0j
    ja: np.ndarray  # (9, 13) the stacked J_Omega_j


def new_tips(n: int = NQ) -> Tips:
    return Tips(
        np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros((2, 3, 3)), np.zeros((3, 3)), np.zeros((9, n)), np.zeros((9, n))
    )


@njit(cache=True)
def joint_frames(q, parent, placement_rot, placement_pos, axis):
    """World rotation (13, 3, 3) and origin (13, 3) of every joint frame at q (joint_frames_into, with
    its arrays made here)."""
    n = q.shape[0]
    rot = np.empty((n, 3, 3))
    pos = np.empty((n, 3))
    joint_frames_into(rot, pos, np.empty((2, 3, 3)), q, parent, placement_rot, placement_pos, axis)
    return rot, pos


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def joint_frames_into(rot, pos, work, q, parent, placement_rot, placement_pos, axis):
    """World rotation rot (13, 3, 3) and origin pos (13, 3) of every joint frame at q, into the arrays
    given (work (2, 3, 3) its scratch): oMi = oMparent . placement . Rot(q).

    Written out element by element: numba's @ on 3x3 matrices goes through BLAS and costs more
    than the whole pass; and into arrays given, which the kernels keep (a new array costs about
    0.1 us, and this runs every control step)."""
    n = q.shape[0]
    base = work[0]
    turn = work[1]
    for i in range(n):
        a = axis[i]
        c, s = np.cos(q[i]), np.sin(q[i])
        for r in range(3):  # Rodrigues for a unit axis: c I + s [a]x + (1 - c) a a^T
            for k in range(3):
                turn[r, k] = (1.0 - c) * a[r] * a[k]
            turn[r, r] += c
        turn[0, 1] -= s * a[2]
        turn[0, 2] += s * a[1]
        turn[1, 0] += s * a[2]
        turn[1, 2] -= s * a[0]
        turn[2, 0] -= s * a[1]
        turn[2, 1] += s * a[0]
        p = parent[i]
        for r in range(3):
            if p < 0:
                pos[i, r] = placement_pos[i, r]
                for k in range(3):
                    base[r, k] = placement_rot[i, r, k]
            else:
                pos[i, r] = pos[p, r]
                for k in range(3):
                    pos[i, r] += rot[p, r, k] * placement_pos[i, k]
                    base[r, k] = 0.0
                    for m in range(3):
                        base[r, k] += rot[p, r, m] * placement_rot[i, m, k]
        for r in range(3):
            for k in range(3):
                rot[i, r, k] = base[r, 0] * turn[0, k] + base[r, 1] * turn[1, k] + base[r, 2] * turn[2, k]


@njit(cache=True)
def tip_kinematics(q, parent, placement_rot, placement_pos, axis, tip_joint, tip_pos):
    """x0 (3, 3) tip centres, jl (9, 13) the stacked J_0j and ja (9, 13) the stacked J_Omega_j.

    Row block 3j..3j+2 belongs to finger j and is zero outside the joints of its chain, so that
    u = jl.T @ F.reshape(9) for fingertip forces F (3, 3). For a revolute joint k with world axis
    z_k at origin o_k: J_0j[:, k] = z_k x (x_0j - o_k) and J_Omega_j[:, k] = z_k.
    """
    rot, pos = joint_frames(q, parent, placement_rot, placement_pos, axis)
    return tips_of_frames(rot, pos, parent, axis, tip_joint, tip_pos)


@njit(cache=True)
def tips_of_frames(rot, pos, parent, axis, tip_joint, tip_pos):
    """tip_kinematics from joint frames already computed (joint_frames): tips_of_frames_into, with
    its arrays made here."""
    n = rot.shape[0]
    x0 = np.empty((3, 3))
    jl = np.empty((9, n))
    ja = np.empty((9, n))
    tips_of_frames_into(x0, jl, ja, rot, pos, parent, axis, tip_joint, tip_pos)
    return x0, jl, ja


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def tips_of_frames_into(x0, jl, ja, rot, pos, parent, axis, tip_joint, tip_pos):
    """tip_kinematics' x0 (3, 3), jl and ja (9, 13) from joint frames already computed
    (joint_frames_into), into the arrays given."""
    jl[:, :] = 0.0
    ja[:, :] = 0.0
    for j in range(3):
        t = tip_joint[j]
        for r in range(3):
            x0[j, r] = (
                pos[t, r] + rot[t, r, 0] * tip_pos[j, 0] + rot[t, r, 1] * tip_pos[j, 1] + rot[t, r, 2] * tip_pos[j, 2]
            )
        k = t
        while k >= 0:  # the joints that carry tip j: its chain back to the palm
            # z_k, the joint's world axis, and d = x_0j - o_k
            z0 = rot[k, 0, 0] * axis[k, 0] + rot[k, 0, 1] * axis[k, 1] + rot[k, 0, 2] * axis[k, 2]
            z1 = rot[k, 1, 0] * axis[k, 0] + rot[k, 1, 1] * axis[k, 1] + rot[k, 1, 2] * axis[k, 2]
            z2 = rot[k, 2, 0] * axis[k, 0] + rot[k, 2, 1] * axis[k, 1] + rot[k, 2, 2] * axis[k, 2]
            d0, d1, d2 = x0[j, 0] - pos[k, 0], x0[j, 1] - pos[k, 1], x0[j, 2] - pos[k, 2]
            jl[3 * j, k] = z1 * d2 - z2 * d1
            jl[3 * j + 1, k] = z2 * d0 - z0 * d2
            jl[3 * j + 2, k] = z0 * d1 - z1 * d0
            ja[3 * j, k], ja[3 * j + 1, k], ja[3 * j + 2, k] = z0, z1, z2
            k = parent[k]


@njit(cache=True, inline="always")
def tips_into(tips, q, hand):
    """The joint frames and the tips at q into `tips` (a Tips; hand a HandChain): joint_frames_into,
    then tips_of_frames_into, without a new array."""
    joint_frames_into(tips.rot, tips.pos, tips.work, q, hand.parent, hand.placement_rot, hand.placement_pos, hand.axis)
    tips_of_frames_into(
        tips.x0, tips.jl, tips.ja, tips.rot, tips.pos, hand.parent, hand.axis, hand.tip_joint, hand.tip_pos
    )


@njit(cache=True)
def tip_poses(qs, parent, placement_rot, placement_pos, axis, tip_joint, tip_pos):
    """For each q of qs (n, 13): the fingertips' rotations (n, 3, 3, 3) (their link's frame) and
    centres (n, 3, 3)."""
    n = qs.shape[0]
    rots = np.empty((n, 3, 3, 3))
    centres = np.empty((n, 3, 3))
    for i in range(n):
        rot, pos = joint_frames(qs[i].copy(), parent, placement_rot, placement_pos, axis)
        for j in range(3):
            t = tip_joint[j]
            rots[i, j] = rot[t]
            for r in range(3):
                centres[i, j, r] = (
                    pos[t, r]
                    + rot[t, r, 0] * tip_pos[j, 0]
                    + rot[t, r, 1] * tip_pos[j, 1]
                    + rot[t, r, 2] * tip_pos[j, 2]
                )
    return rots, centres


def hand_only_mjcf(path: Path) -> ET.Element:
    """The MJCF with only the hand: no keyframe (it also sets the object), no contact pairs."""
    root = ET.parse(path).getroot()
    for tag in ("keyframe", "contact", "actuator"):
        for elem in root.findall(tag):
            root.remove(elem)
    worldbody = root.find("worldbody")
    bodies = worldbody.findall("body") if worldbody is not None else []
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
    missing = [g for g in TIP_GEOMS if g not in sizes]
    if missing:
        raise BlindgraspError(f"{path}: no fingertip geom named {missing[0]}")
    return np.array([sizes[g] for g in TIP_GEOMS])


@dataclass(frozen=True)
class TipState:
    """Fingertip centres and Jacobians, fingers stacked in the order index, middle, thumb.

    x0: (3, 3), row j is x_0j. jac: (9, 13), rows 3j:3j+3 are J_0j placed in the columns of
    finger j (zero elsewhere), so that u = jac.T @ F.reshape(9) for fingertip forces F (3, 3).
    jac_angular: (9, 13), the same for J_Omega_j (world frame).
    """

    x0: np.ndarray  # (3, 3)
    jac: np.ndarray  # (9, 13)
    jac_angular: np.ndarray  # (9, 13)


class HandKinematics:
    """Forward kinematics of the three fingers: Pinocchio's model of the MJCF, compiled evaluation."""

    def __init__(self, mjcf: Path | str = HAND_XML) -> None:
        mjcf = Path(mjcf)
        self.mjcf = mjcf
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
        self.chain = _chain_from_model(self.model, self.frame_ids)

    def tips(self, q: np.ndarray) -> TipState:
        """x_0j, J_0j and J_Omega_j (world-aligned) for all fingers at joint angles q (13,)."""
        x0, jl, ja = tip_kinematics(self._joints(q), *self.chain[:6])
        return TipState(x0, jl, ja)

    def joint_origins(self, q: np.ndarray) -> np.ndarray:
        """(13, 3) world position of every joint (where the drawn links start)."""
        return joint_frames(self._joints(q), *self.chain[:4])[1]

    def tips_pinocchio(self, q: np.ndarray) -> TipState:
        """The same as tips(), by Pinocchio's own algorithms: the reference for the tests."""
        model, data = self.model, self.data
        q = self._joints(q)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        x0 = np.array([data.oMf[fid].translation for fid in self.frame_ids])
        jl, ja = np.zeros((9, NQ)), np.zeros((9, NQ))
        for j, fid in enumerate(self.frame_ids):
            full = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            jl[3 * j : 3 * j + 3] = full[:3]
            ja[3 * j : 3 * j + 3] = full[3:]
        return TipState(x0, jl, ja)

    @staticmethod
    def _joints(q) -> np.ndarray:
        q = np.ascontiguousarray(q, dtype=float)
        if q.shape != (NQ,):
            raise BlindgraspError(f"expected {NQ} joint angles, got shape {q.shape}")
        return q


def _chain_from_model(model: pin.Model, frame_ids) -> HandChain:
    """The HandChain of a Pinocchio model of the hand (revolute joints only)."""
    n = model.njoints - 1
    axis = np.zeros((n, 3))
    for i in range(n):
        joint = model.joints[i + 1]
        name = joint.shortname()
        if name in _AXIS_OF_JOINT_TYPE:
            axis[i] = _AXIS_OF_JOINT_TYPE[name]
        elif name == "JointModelRevoluteUnaligned":
            axis[i] = np.asarray(joint.extract().axis) / np.linalg.norm(joint.extract().axis)
        else:
            raise BlindgraspError(f"joint {model.names[i + 1]}: only revolute joints are supported, got {name}")
    frames = [model.frames[f] for f in frame_ids]  # placements relative to their parent joint
    return HandChain(
        parent=np.array([model.parents[i + 1] - 1 for i in range(n)], dtype=np.int64),
        placement_rot=np.array([model.jointPlacements[i + 1].rotation for i in range(n)]),
        placement_pos=np.array([model.jointPlacements[i + 1].translation for i in range(n)]),
        axis=axis,
        tip_joint=np.array([f.parentJoint - 1 for f in frames], dtype=np.int64),
        tip_pos=np.array([f.placement.translation for f in frames]),
        mass=np.array([model.inertias[i + 1].mass for i in range(n)]),
        lever=np.array([model.inertias[i + 1].lever for i in range(n)]),
        inertia=np.array([model.inertias[i + 1].inertia for i in range(n)]),
    )
