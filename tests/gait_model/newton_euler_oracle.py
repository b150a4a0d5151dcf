"""Independent oracle: Newton-Euler inverse dynamics of the pinned planar 5-link chain (numpy).

Written from free-body diagrams, without the Lagrangian or CasADi: given the posture, rates
and accelerations it returns the joint torques ``[u1, u2, q1, q2, P1]`` that produce them
(swing ankle torque ``P2`` and swing-ankle ground force ``R2`` given). Conventions of
gait_contract.joints: ``q_i`` acts on thigh i (reaction on the trunk), ``u_i`` on shin i
(reaction on thigh i), the ground acts with ``-P_i`` on shin i.
"""

from __future__ import annotations

import numpy as np

from gait_model.anthropometry import BipedParameters


def _down(th: float) -> np.ndarray:
    return np.array([np.sin(th), -np.cos(th)])


def _down_d(th: float) -> np.ndarray:   # d/dth of _down
    return np.array([np.cos(th), np.sin(th)])


def _up(th: float) -> np.ndarray:
    return np.array([-np.sin(th), np.cos(th)])


def _up_d(th: float) -> np.ndarray:
    return np.array([-np.cos(th), -np.sin(th)])


def _cross(r: np.ndarray, f: np.ndarray) -> float:
    return float(r[0] * f[1] - r[1] * f[0])


def _acc(unit, unit_d, th, dth, ddth, length):
    """Acceleration of ``length * unit(th)``: tangential and centripetal parts."""
    return length * (unit_d(th) * ddth - unit(th) * dth**2)


def inverse_dynamics(p: BipedParameters, z, dz, ddz, P2=0.0, R2=(0.0, 0.0)) -> np.ndarray:
    """Joint torques ``[u1, u2, q1, q2, P1]`` (N·m) for the motion ``(z, dz, ddz)``."""
    psi, a1, a2, b1, b2 = z
    dpsi, da1, da2, db1, db2 = dz
    ddpsi, dda1, dda2, ddb1, ddb2 = ddz
    g = np.array([0.0, -p.g])
    R2 = np.asarray(R2, dtype=float)
    Ia = p.Ja0 - p.ma * p.a**2     # about the thigh COM
    Ib = p.Jb - p.mb * p.b**2      # about the shin COM
    Ik = p.J - p.mk * p.r**2       # about the trunk COM
    mh = p.M - (p.mk + 2 * p.ma + 2 * p.mb)   # point mass at the hip

    # Positions (stance ankle at the origin).
    ankle1 = np.zeros(2)
    knee1 = ankle1 - p.Lb * _down(b1)
    hip = knee1 - p.La * _down(a1)
    c_sh1 = knee1 + p.b * _down(b1)
    c_th1 = hip + p.a * _down(a1)
    c_tr = hip + p.r * _up(psi)
    c_th2 = hip + p.a * _down(a2)
    knee2 = hip + p.La * _down(a2)
    c_sh2 = knee2 + p.b * _down(b2)
    ankle2 = knee2 + p.Lb * _down(b2)

    # Accelerations, outward from the pinned ankle.
    acc_knee1 = -_acc(_down, _down_d, b1, db1, ddb1, p.Lb)
    acc_hip = acc_knee1 - _acc(_down, _down_d, a1, da1, dda1, p.La)
    acc_sh1 = acc_knee1 + _acc(_down, _down_d, b1, db1, ddb1, p.b)
    acc_th1 = acc_hip + _acc(_down, _down_d, a1, da1, dda1, p.a)
    acc_tr = acc_hip + _acc(_up, _up_d, psi, dpsi, ddpsi, p.r)
    acc_th2 = acc_hip + _acc(_down, _down_d, a2, da2, dda2, p.a)
    acc_knee2 = acc_hip + _acc(_down, _down_d, a2, da2, dda2, p.La)
    acc_sh2 = acc_knee2 + _acc(_down, _down_d, b2, db2, ddb2, p.b)

    # Swing shin: force F_k2 from the swing thigh at the knee, R2 from the ground at the ankle.
    F_k2 = p.mb * acc_sh2 - p.mb * g - R2
    u2_minus_P2 = Ib * ddb2 - _cross(knee2 - c_sh2, F_k2) - _cross(ankle2 - c_sh2, R2)
    u2 = u2_minus_P2 + P2
    # Swing thigh: F_h2 from the hip node at the hip, -F_k2 at the knee.
    F_h2 = p.ma * acc_th2 - p.ma * g + F_k2
    q2 = Ia * dda2 - _cross(hip - c_th2, F_h2) + _cross(knee2 - c_th2, F_k2) + u2
    # Trunk: F_t from the hip node.
    F_t = p.mk * acc_tr - p.mk * g
    q1 = -Ik * ddpsi + _cross(hip - c_tr, F_t) - q2
    # Hip node (point mass mh): F_s from the stance thigh, reactions -F_h2, -F_t.
    F_s = mh * acc_hip - mh * g + F_h2 + F_t
    # Stance thigh: -F_s at the hip, F_k1 from the stance shin at the knee.
    F_k1 = p.ma * acc_th1 - p.ma * g + F_s
    u1 = q1 + _cross(hip - c_th1, -F_s) + _cross(knee1 - c_th1, F_k1) - Ia * dda1
    # Stance shin: -F_k1 at the knee, F_g from the ground at the ankle.
    F_g = p.mb * acc_sh1 - p.mb * g + F_k1
    P1 = u1 + _cross(knee1 - c_sh1, -F_k1) + _cross(ankle1 - c_sh1, F_g) - Ib * ddb1
    return np.array([u1, u2, q1, q2, P1])


def forward_dynamics(p: BipedParameters, z, dz, w, R2=(0.0, 0.0)) -> np.ndarray:
    """Accelerations from the oracle: its torques are affine in ``ddz``; solve for ``ddz``."""
    w = np.asarray(w, dtype=float)
    base = inverse_dynamics(p, z, dz, np.zeros(5), P2=w[5], R2=R2)
    K = np.column_stack([
        inverse_dynamics(p, z, dz, e, P2=w[5], R2=R2) - base for e in np.eye(5)])
    return np.linalg.solve(K, w[:5] - base)
