"""The observers of a control step, compiled, shared by both backends' kernels: the forces
observer (control/force_observer.py), the blind observer told which contacts to trust
(control/observer.py), the object's steering on the estimate (control/steer.py)."""

from __future__ import annotations

from numba import njit

from blindgrasp.control.force_observer import S_CODE, S_F, S_ON, S_SQUEEZE, W_ON, W_SLIP_AWARE, force_step
from blindgrasp.control.gravity import T_GRAVITY, T_REFLEX, T_US
from blindgrasp.control.kinematics import NQ
from blindgrasp.control.law import P_C
from blindgrasp.control.observer import NO_FORCES, NONE_SLIP, observer_step
from blindgrasp.control.steer import G_MODE, steer_into


@njit(cache=True, inline="always")
def squeeze_of(felt) -> float:
    """The reflex's factor on the squeeze's f_d: the forces observer's, 1.0 while it is off."""
    if felt.switches[W_ON] > 0.5 and felt.state[S_ON] > 0.5:
        return felt.state[S_SQUEEZE]
    return 1.0


@njit(cache=True, inline="always")
def observe(tips, qd, motor, hand, law, observer):
    """One control step of the observers at the q, q_dot the controller is given (tips its joint
    frames and tips: control.kinematics.Tips), motor the torque held over the step that led here
    (before the law replaces it). Returns the targets the law is given (law.target, or the steered
    ones) and the squeeze factor. Into the groups' arrays: no new array while every contact holds."""
    felt = observer.felt
    x0, jl, ja = tips.x0, tips.jl, tips.ja
    on = felt.switches[W_ON] > 0.5
    if on:
        terms = law.terms
        force_step(
            felt.state,
            felt.terms,
            felt.work,
            tips.rot,
            tips.pos,
            x0,
            jl,
            ja,
            qd,
            motor,
            law.gains[P_C : P_C + NQ],
            1.0 if terms[T_US] > 0.5 else 0.0,
            terms[T_GRAVITY : T_GRAVITY + 3],
            observer.dt,
            hand,
            observer.state,
            observer.known,
            felt.feel,
            terms[T_REFLEX] > 0.5,
        )
    if on and felt.switches[W_SLIP_AWARE] > 0.5:
        codes, forces = felt.state[S_CODE : S_CODE + 3], felt.state[S_F : S_F + 9].reshape(3, 3)
    else:
        codes, forces = NONE_SLIP, NO_FORCES
    observer_step(observer.state, observer.work, x0, jl, ja, qd, observer.dt, observer.known, codes, forces)
    given = law.target
    if observer.goal[G_MODE] > 0.5:
        steer_into(observer.command, observer.steering, observer.goal, observer.state, x0)
        given = observer.command
    return given, squeeze_of(felt)
