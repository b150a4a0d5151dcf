"""Symbolic Lagrangian of the planar 5-link biped (CasADi SX), DESIGN section 4.

Geometry (gait_contract.joints): absolute angles from the vertical, counter-clockwise
positive, x forward, y up. With the hip joint at ``p_O``:

* trunk COM ``p_O + r (-sin psi, cos psi)``, neck ``p_O + L_trunk (-sin psi, cos psi)``;
* knee ``i``: ``p_O + La (sin alpha_i, -cos alpha_i)``, thigh COM at ``a`` along it;
* ankle ``i``: ``knee_i + Lb (sin beta_i, -cos beta_i)``, shin COM at ``b`` along it;
* a point mass ``M - (mk+2ma+2mb)`` at the hip joint (non-zero only for the seed's defect 2).

Kinetic energy = sum of ``1/2 m |v_com|^2 + 1/2 I_com omega^2``; potential ``g sum m y``.
Joint torques enter through their virtual work
``sum_i q_i (d alpha_i - d psi) + u_i (d beta_i - d alpha_i) - P_i d beta_i``.
Nothing here transcribes the seed's matrices; they are derived (and checked in the tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from gait_model.anthropometry import BipedParameters

__all__ = ['Lagrangian', 'chain_points', 'free_lagrangian', 'joint_work']


@dataclass(frozen=True)
class Lagrangian:
    """Energies of one set of generalised coordinates (all SX expressions)."""

    q: ca.SX
    dq: ca.SX
    T: ca.SX
    V: ca.SX


def _down(angle: ca.SX) -> ca.SX:
    """Unit vector of a segment hanging from its proximal joint at ``angle``."""
    return ca.vertcat(ca.sin(angle), -ca.cos(angle))


def _up(angle: ca.SX) -> ca.SX:
    """Unit vector of the trunk from the hip at ``angle``."""
    return ca.vertcat(-ca.sin(angle), ca.cos(angle))


def chain_points(p: BipedParameters, hip: ca.SX, z: ca.SX) -> dict[str, ca.SX]:
    """Joint and COM positions (2-vectors) for hip position ``hip`` and angles ``z``."""
    psi, a1, a2, b1, b2 = (z[i] for i in range(5))
    knee1 = hip + p.La * _down(a1)
    knee2 = hip + p.La * _down(a2)
    return {
        'hip': hip,
        'trunk_com': hip + p.r * _up(psi),
        'trunk_top': hip + p.trunk_length_m * _up(psi),
        'thigh1_com': hip + p.a * _down(a1),
        'thigh2_com': hip + p.a * _down(a2),
        'knee1': knee1,
        'knee2': knee2,
        'shin1_com': knee1 + p.b * _down(b1),
        'shin2_com': knee2 + p.b * _down(b2),
        'ankle1': knee1 + p.Lb * _down(b1),
        'ankle2': knee2 + p.Lb * _down(b2),
    }


def _energies(p: BipedParameters, pts: dict[str, ca.SX], q: ca.SX, dq: ca.SX, z: ca.SX,
              dz: ca.SX) -> tuple[ca.SX, ca.SX]:
    def vel(x: ca.SX) -> ca.SX:
        return ca.jtimes(x, q, dq)

    bodies = [  # (mass, COM, inertia about COM, angular rate)
        (p.mk, pts['trunk_com'], p.J - p.mk * p.r**2, dz[0]),
        (p.ma, pts['thigh1_com'], p.Ja0 - p.ma * p.a**2, dz[1]),
        (p.ma, pts['thigh2_com'], p.Ja0 - p.ma * p.a**2, dz[2]),
        (p.mb, pts['shin1_com'], p.Jb - p.mb * p.b**2, dz[3]),
        (p.mb, pts['shin2_com'], p.Jb - p.mb * p.b**2, dz[4]),
        (p.hip_point_mass_kg, pts['hip'], 0.0, 0.0),
    ]
    T = 0
    V = 0
    for m, c, inertia, w in bodies:
        v = vel(c)
        T = T + 0.5 * m * ca.dot(v, v) + 0.5 * inertia * w * w
        V = V + p.g * m * c[1]
    return T, V


def free_lagrangian(p: BipedParameters) -> tuple[Lagrangian, dict[str, ca.SX]]:
    """Free-hip form: ``q = [x, y, psi, alpha1, alpha2, beta1, beta2]`` (hip position, m)."""
    q = ca.SX.sym('q', 7)
    dq = ca.SX.sym('dq', 7)
    hip = q[0:2]
    z = q[2:7]
    dz = dq[2:7]
    pts = chain_points(p, hip, z)
    T, V = _energies(p, pts, q, dq, z, dz)
    return Lagrangian(q, dq, T, V), pts


def pinned_lagrangian(p: BipedParameters) -> tuple[Lagrangian, dict[str, ca.SX]]:
    """Single support, stance ankle pinned at the origin: ``q = z`` (5 angles)."""
    z = ca.SX.sym('z', 5)
    dz = ca.SX.sym('dz', 5)
    hip = -(p.La * _down(z[1]) + p.Lb * _down(z[3]))   # stance ankle at (0, 0)
    pts = chain_points(p, hip, z)
    T, V = _energies(p, pts, z, dz, z, dz)
    return Lagrangian(z, dz, T, V), pts


def joint_work(z: ca.SX, w: ca.SX) -> ca.SX:
    """Virtual work potential of the joint torques ``w = [u1,u2,q1,q2,P1,P2]`` (linear in z).

    ``q_i`` acts on thigh i, reaction on the trunk; ``u_i`` on shin i, reaction on thigh i;
    the ground acts with ``-P_i`` on shin i.
    """
    psi, a1, a2, b1, b2 = (z[i] for i in range(5))
    u1, u2, q1, q2, P1, P2 = (w[i] for i in range(6))
    return (q1 * (a1 - psi) + q2 * (a2 - psi) + u1 * (b1 - a1) + u2 * (b2 - a2)
            - P1 * b1 - P2 * b2)


def equations_of_motion(lag: Lagrangian) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Mass matrix ``B(q)``, bias ``h(q, dq)`` (so that ``B ddq + h = Q``) and gravity ``dV/dq``."""
    L_dq = ca.gradient(lag.T, lag.dq)
    B = ca.jacobian(L_dq, lag.dq)
    B = 0.5 * (B + B.T)
    gravity = ca.gradient(lag.V, lag.q)
    h = ca.mtimes(ca.jacobian(L_dq, lag.q), lag.dq) - ca.gradient(lag.T, lag.q) + gravity
    return B, h, gravity
