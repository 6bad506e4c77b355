"""The MuJoCo pipeline in compiled code: physics, the eq. (9) contact law, the blind controller,
the checks and the sample rows, with no Python between steps.

mj_step is MuJoCo's own (called through its C address, sim/backends/mujoco_native.py); everything after
it is numba: the per-pair solref of the fingertip law from this step's contacts, the
controller on the new q and q_dot (compiled kinematics and (27)), the torque into ctrl. The loop
releases the GIL: the app's viser thread runs while the physics steps. mjData's contacts and
constraint arrays are read through their pointers at offsets checked against the bindings.

The physics step's loop, mj_advance, is compiled without numba's reference counts (`_nrt=False`).
With them, each array taken from an argument group or sliced calls NRT_incref and NRT_decref,
which LLVM cannot optimise across: a held grasp's step took 19.4 us against 17.3 (one process,
the two compilations alternated). Without them an array made in the loop does not compile, and
each compiled function the loop calls, unless inlined, states `_nrt=True`: a callee takes its
caller's mode otherwise, and one compiled uncounted that returned an array to a counting caller
would corrupt the heap (tests/test_uncounted.py).
"""

from __future__ import annotations

import mujoco
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from blindgrasp.control.kinematics import NQ, tips_into
from blindgrasp.control.law import P_C, control_into
from blindgrasp.control.rotations import quat_to_matrix_into
from blindgrasp.sim.backends.checks import (
    STATUS_BAD_ACCELERATION,
    STATUS_BAD_POSITION,
    STATUS_BAD_VELOCITY,
    STATUS_OK,
    STATUS_TIP_THROUGH,
)
from blindgrasp.sim.backends.fingertip import K_F, TANGENTS, elastic_energy, face_geometry_into, normal_damping
from blindgrasp.sim.backends.hand_dynamics import energies_of_frames_into
from blindgrasp.sim.backends.kernel_args import in_roles
from blindgrasp.sim.backends.mujoco_native import (
    CON_DIST,
    CON_EFC_ADDRESS,
    CON_FRAME,
    CON_GEOM,
    CON_POS,
    CON_SIZE,
    OFF_CONTACT,
    OFF_EFC_DIAGA,
    OFF_EFC_FORCE,
    OFF_EFC_VEL,
    OFF_NCON,
    OFF_TIME,
    OFF_WARNING,
    WARN_NUMBER,
    WARN_SIZE,
)
from blindgrasp.sim.backends.observing import observe
from blindgrasp.sim.backends.push import P_SPRING, P_WRENCH, push_wrench_into
from blindgrasp.sim.backends.snapshot import object_energy, write_row

# Constant contact impedance (solimp dmin = dmax). Small keeps the normal response close to a
# plain spring's; below ~0.05 the soft friction of MuJoCo's main solve gives the noslip pass
# more than it can correct and the tips creep (measured: 10 mm/s at 0.02, < 1 um/s at 0.05-0.9).
D_IMP = 0.1
# MuJoCo's warnings for a bad state (it resets the state when it counts one of them), and the
# status each gives (sim/backends/checks.py).
BAD_STATE_WARNINGS = (
    (int(mujoco.mjtWarning.mjWARN_BADQPOS), STATUS_BAD_POSITION),
    (int(mujoco.mjtWarning.mjWARN_BADQVEL), STATUS_BAD_VELOCITY),
    (int(mujoco.mjtWarning.mjWARN_BADQACC), STATUS_BAD_ACCELERATION),
)
NO_CONSTRAINT = np.full(6, np.nan)  # a sample's rolling-constraint forces: none (MuJoCo's friction holds the contacts)


@intrinsic
def _read(typingctx, address, kind):
    """The value of type `kind` (np.float64, np.int32, np.int64) at an int64 address: MuJoCo's memory
    read in place, with no array view made (the uncounted step loop can be handed none: the module's
    docstring)."""
    value_type = kind.instance_type

    def codegen(context, builder, signature, args):
        pointer = builder.inttoptr(args[0], context.get_value_type(value_type).as_pointer())
        return builder.load(pointer)

    return value_type(types.int64, kind), codegen


@intrinsic
def _call_step(typingctx, function, model, data):
    """function(model, data) for the C function at address `function` (mj_step's signature)."""

    def codegen(context, builder, signature, args):
        pointer = ir.PointerType(ir.IntType(8))
        fnty = ir.FunctionType(ir.VoidType(), [pointer, pointer])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(fn, [builder.inttoptr(args[1], pointer), builder.inttoptr(args[2], pointer)])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.int64), codegen


@njit(nogil=True, cache=True)
def raw_steps(n, step_fn, m_ptr, d_ptr):
    """n bare mj_steps (no contact law, no controller, no checks): the bench's measure of MuJoCo's own step."""
    for _ in range(n):
        _call_step(step_fn, m_ptr, d_ptr)


@njit(cache=True, inline="always")
def _int32(address):
    return _read(address, np.int32)


@njit(cache=True, inline="always")
def _address(address):
    return _read(address, np.int64)


@njit(cache=True, inline="always")
def _double(address):
    return _read(address, np.float64)


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def contact_law(mj, contacts, physics):
    """Each fingertip pair's direct solref (-K, -B) from this step's contacts (mujoco_backend's
    docstring): K = k_f r (1 - D) A, B = b_f(r) (1 - D) A, r the penetration, A MuJoCo's efc_diagA."""
    mj, contacts, physics = in_roles("mj contacts physics", mj, contacts, physics)
    d_ptr, offs, radii = mj.d_ptr, mj.offs, physics.radii
    finger_of_geom, pair_of_finger, pair_solref = contacts.finger_of_geom, contacts.pair_of_finger, contacts.pair_solref
    ncon = _int32(d_ptr + offs[OFF_NCON])
    if ncon == 0:
        return
    base = _address(d_ptr + offs[OFF_CONTACT])
    diag = _address(d_ptr + offs[OFF_EFC_DIAGA])
    for i in range(ncon):
        c = base + i * offs[CON_SIZE]
        j = finger_of_geom[_int32(c + offs[CON_GEOM])]
        row = _int32(c + offs[CON_EFC_ADDRESS])
        if j < 0 or row < 0:
            continue
        r = min(max(-_double(c + offs[CON_DIST]), 0.0), radii[j])
        scale = (1.0 - D_IMP) * _double(diag + 8 * row)
        pair_solref[pair_of_finger[j], 0] = -K_F * r * scale
        pair_solref[pair_of_finger[j], 1] = -normal_damping(r, radii[j]) * scale


@njit(cache=True)
def control(mj, hand, law, target, out, squeeze):
    """(27) (and u_g when on) at the present q, q_dot into ctrl, given `target` (law.target or the
    steered targets) and the reflex's squeeze factor; MuJoCo applies -C q_dot itself (dof_damping)."""
    mj, hand, law, out = in_roles("mj hand law out", mj, hand, law, out)
    tips_into(out.tips, mj.qpos[:NQ], hand)
    control_at(out.tips, mj.qvel[:NQ], mj.ctrl, hand, law, target, out, squeeze)


@njit(cache=True, inline="always")
def control_at(tips, qd, ctrl, hand, law, target, out, squeeze):
    """control() with the joint frames and tips at q already computed (tips: the step computes them
    once for the controller and the observers)."""
    gains, terms = law.gains, law.terms
    torques = control_into(
        tips,
        qd,
        law.radii,
        gains,
        target,
        terms,
        hand,
        out.work,
        out.torques,
        out.forces,
        out.frame,
        out.scalars,
        squeeze,
    )
    damping = 1.0 if terms[0] else 0.0
    for k in range(NQ):
        ctrl[k] = torques[0, k] + damping * gains[P_C + k] * qd[k]


@njit(cache=True, _nrt=True)  # counted whoever calls it: the uncounted step loop does (mujoco_kernels)
def apply_push(mj, push):
    """The push of sim/backends/push.py at the object's present state into xfrc_applied (and push.wrench)."""
    qpos, qvel, obj_qpos, obj_dof = mj.qpos, mj.qvel, mj.obj_qpos, mj.obj_dof
    push_params, push_out = push.params, push.wrench
    if push_params[P_SPRING] < 0.5:  # a constant wrench (or none): no state needed
        for i in range(6):
            push_out[i] = push_params[P_WRENCH + i]
    else:
        quat_to_matrix_into(push.R, qpos[obj_qpos + 3 : obj_qpos + 7])
        push_wrench_into(
            push_params,
            qpos[obj_qpos : obj_qpos + 3],
            push.R,
            qvel[obj_dof : obj_dof + 3],
            qvel[obj_dof + 3 : obj_dof + 6],
            push_out,
            push.turn,
            push.angle,
        )
    for i in range(6):
        mj.xfrc[mj.obj_body, i] = push_out[i]


@njit(nogil=True, cache=True, _nrt=False)
def mj_advance(n, every, mj, contacts, hand, law, out, physics, push, observer):
    """n physics steps: the push on the object (sim/backends/push.py), mj_step, the contact law, the
    observers (sim/backends/observing.py: the forces observer and the blind observer, a step of
    observer.dt) and the controller every `every` steps, all from the same q, q_dot; with the goal's
    mode "object" the law gets the targets in observer.command, corrected from the estimate
    (control/steer.py), else law.target. Returns a
    status of sim/backends/checks.py: STATUS_OK, one for
    MuJoCo's bad-state warnings (it resets the state: caught, not hidden), or STATUS_TIP_THROUGH + j
    when fingertip j went through the object. Uncounted (the module's docstring): it makes no array,
    and it returns a status, never an array."""
    mj, contacts, hand, law, out, physics, push, observer = in_roles(
        "mj contacts hand law out physics push observer", mj, contacts, hand, law, out, physics, push, observer
    )
    d_ptr, offs, steps = mj.d_ptr, mj.offs, mj.steps
    finger_of_geom, radii = contacts.finger_of_geom, physics.radii
    tips = out.tips
    for _ in range(n):
        apply_push(mj, push)
        _call_step(mj.step_fn, mj.m_ptr, d_ptr)
        steps[0] += 1
        contact_law(mj, contacts, physics)  # every step
        if steps[0] % every == 0:  # q, q_dot: MuJoCo's, read in place (nothing writes them before the next mj_step)
            qd = mj.qvel[:NQ]
            tips_into(tips, mj.qpos[:NQ], hand)  # the joint frames and tips, once for the controller and the observers
            given, squeeze = observe(tips, qd, mj.ctrl, hand, law, observer)  # ctrl: the torque held
            control_at(tips, qd, mj.ctrl, hand, law, given, out, squeeze)
    for w, status in BAD_STATE_WARNINGS:
        if _int32(d_ptr + offs[OFF_WARNING] + w * offs[WARN_SIZE] + offs[WARN_NUMBER]) > 0:
            return status
    ncon = _int32(d_ptr + offs[OFF_NCON])
    base = _address(d_ptr + offs[OFF_CONTACT])
    for i in range(ncon):
        c = base + i * offs[CON_SIZE]
        j = finger_of_geom[_int32(c + offs[CON_GEOM])]
        if j >= 0 and -_double(c + offs[CON_DIST]) >= radii[j]:
            return STATUS_TIP_THROUGH + j
    return STATUS_OK


@njit(cache=True)
def mj_sample(row, mj, contacts, hand, law, out, physics, push, observer):
    """One flat sample row (sim.backend.ROW) of the state after the last step: q, q_dot, the
    object's pose and velocity, the tips and faces at that state; f_j, the contact forces in the
    faces' axes, the slip and MuJoCo's contact points from the contact solve of the last step; the
    controller's last outputs (with law.target, the set-point's); the energy; the observers'. Into
    the scratch of physics.sample and out.tips: no new array (a run takes a row every 4 steps)."""
    mj, contacts, hand, law, out, physics, push, observer = in_roles(
        "mj contacts hand law out physics push observer", mj, contacts, hand, law, out, physics, push, observer
    )
    sample_into(row, False, mj, contacts, hand, law, out, physics, push, observer)


@njit(cache=True, inline="always")
def sample_into(row, tips_current, mj, contacts, hand, law, out, physics, push, observer):
    """mj_sample's row; tips_current: out.tips hold this q's already (the last step's controller
    computed them: mj_record), so they are not computed again."""
    d_ptr, offs, qpos, qvel, obj_qpos, obj_dof = mj.d_ptr, mj.offs, mj.qpos, mj.qvel, mj.obj_qpos, mj.obj_dof
    finger_of_geom, slip, slip_t = contacts.finger_of_geom, contacts.slip, contacts.slip_t
    parent, axis = hand.parent, hand.axis
    gravity, work = physics.gravity, physics.sample
    t = _double(d_ptr + offs[OFF_TIME])
    q = qpos[:NQ]  # MuJoCo's state, read in place (nothing writes it here)
    qd = qvel[:NQ]
    x = qpos[obj_qpos : obj_qpos + 3]
    R = work.R
    quat_to_matrix_into(R, qpos[obj_qpos + 3 : obj_qpos + 7])
    v = qvel[obj_dof : obj_dof + 3]  # world frame
    w_body = qvel[obj_dof + 3 : obj_dof + 6]  # the free joint's angular velocity: body frame
    tips = out.tips  # the controller's scratch (each control step computes it again before reading it)
    if not tips_current:
        tips_into(tips, q, hand)  # one pass of the joint frames for the tips and the energies
    x0 = tips.x0
    kinetic, potential_g = energies_of_frames_into(
        work.bodies, tips.rot, tips.pos, qd, gravity, parent, axis, hand.mass, hand.lever, hand.inertia
    )
    dr, normals, points = work.dr, work.normals, work.points
    face_geometry_into(dr, normals, points, x0, x, R, physics.radii, physics.half)
    f, f_true, active, on_tip = work.f, work.f_true, work.active, work.on_tip
    f[:] = 0.0
    f_true[:, :] = 0.0
    active[:] = 0.0
    ncon = _int32(d_ptr + offs[OFF_NCON])
    base = _address(d_ptr + offs[OFF_CONTACT])
    force = _address(d_ptr + offs[OFF_EFC_FORCE])
    vel = _address(d_ptr + offs[OFF_EFC_VEL])
    dt = t - slip_t[0]
    for i in range(ncon):  # elliptic cones: a contact's first row is the normal, the next two the tangents
        c = base + i * offs[CON_SIZE]
        j = finger_of_geom[_int32(c + offs[CON_GEOM])]
        efc = _int32(c + offs[CON_EFC_ADDRESS])
        if j < 0 or efc < 0:
            continue
        f[j] = _double(force + 8 * efc)
        active[j] = 1.0
        # the force on the tip: minus the contact's on geom2 (the object), the frame's rows (normal,
        # tangent, tangent) weighted by the normal row and the two friction rows of the solve
        frame = c + offs[CON_FRAME]  # 3 rows of 3 doubles: the normal, the two tangents
        solved = force + 8 * efc  # 3 doubles: the normal row's force, the two friction rows'
        f_n, f_t1, f_t2 = _double(solved), _double(solved + 8), _double(solved + 16)
        for k in range(3):
            column = frame + 8 * k
            on_tip[k] = -(f_n * _double(column) + f_t1 * _double(column + 24) + f_t2 * _double(column + 48))
        for k in range(3):
            f_true[j, 0] += on_tip[k] * normals[j, k]
            f_true[j, 1] += on_tip[k] * R[k, TANGENTS[j, 0]]
            f_true[j, 2] += on_tip[k] * R[k, TANGENTS[j, 1]]
        # MuJoCo's own contact point, along the face (it sits halfway into the penetration: moved
        # onto the face plane, where p_j of (8) is, so that the force is drawn from the face).
        pos = c + offs[CON_POS]  # 3 doubles
        depth = 0.0
        for k in range(3):
            depth += (points[j, k] - _double(pos + 8 * k)) * normals[j, k]
        for k in range(3):
            points[j, k] = _double(pos + 8 * k) + depth * normals[j, k]
        tangential = vel + 8 * efc  # 3 doubles: the normal's, then the tangents'
        slip[j] += np.sqrt(_double(tangential + 8) ** 2 + _double(tangential + 16) ** 2) * dt
    slip_t[0] = t
    kinetic, potential_g = object_energy(kinetic, potential_g, x, v, w_body, physics.mass, physics.inertia, gravity)
    stored = work.stored  # (9)'s spring holds energy only where MuJoCo has the tip on the object:
    for j in range(3):  # off it, dr is the distance to a face plane, not a deformation
        stored[j] = dr[j] if active[j] > 0.5 else 0.0
    energy = kinetic + elastic_energy(stored, False) + out.scalars[0] + potential_g
    write_row(
        row,
        t,
        q,
        qd,
        out.torques,
        out.forces,
        x0,
        out.frame,
        law.target,
        x,
        R,
        v,
        w_body,
        f,
        dr,
        active,
        slip,
        points,
        normals,
        energy,
        np.nan,
        NO_CONSTRAINT,
        push.wrench,
        observer.state,
        f_true,
        observer.felt.state,
    )


@njit(nogil=True, cache=True)
def mj_record(per_sample, every, rows, mj, contacts, hand, law, out, physics, push, observer):
    """A sample row into each of rows after per_sample steps (mj_advance). Returns (rows written,
    the status that stopped it: 0 if none did)."""
    mj, contacts, hand, law, out, physics, push, observer = in_roles(
        "mj contacts hand law out physics push observer", mj, contacts, hand, law, out, physics, push, observer
    )
    n_samples = rows.shape[0]
    for i in range(n_samples):
        status = mj_advance(per_sample, every, mj, contacts, hand, law, out, physics, push, observer)
        if status != 0:
            return i, status
        # when the last step ran the controller (every `every` steps), its tips, at this q, are the sample's
        sample_into(
            rows[i], per_sample > 0 and mj.steps[0] % every == 0, mj, contacts, hand, law, out, physics, push, observer
        )
    return n_samples, 0
