"""Shared test cases for the MPC tests: a model, a nearby reachable step, a linear model, the
bundled default gait's schedule and its landing-consistent double-support plans."""

from __future__ import annotations

import casadi as ca
import numpy as np

from gait_contract.joints import Stance
from gait_contract.records import StepPlan
from gait_model.config import ModelConfig
from gait_model.dynamics import linearisation

CONFIG = ModelConfig()


def model():
    """The default (de Leva, 70 kg, 1.78 m) nonlinear model, cached by gait_model."""
    return CONFIG.build()



def default_gait_schedule(steps: int = 2):
    """The bundled default gait's ``Schedule`` of ``steps`` steps, in the model's lengths."""
    from gait_mocap.playback import load_schedule

    params = CONFIG.parameters()
    return load_schedule(None, steps=steps, thigh_length_m=params.La,
                         shin_length_m=params.Lb)[2]


def pinned_ds():
    """``DoubleSupportSettings`` with the stance ankle pinned (heel rocker off) and the
    swing-thigh weight chosen for it (1e3): the double-support unit cases were written for
    this model and check the OCP machinery on it; the default rolls (``test_heel_rocker_*``,
    the pipeline tests)."""
    from gait_mpc.double_support import DoubleSupportSettings

    return DoubleSupportSettings(heel_rocker_pitch_deg=0.0, swing_tracking_weight=1e3)


def landing_plans_of(schedule, mpc):
    """``schedule``'s plans with landing-consistent boundaries for the double-support
    ``mpc`` (``gait_mpc.double_support.landing_plans`` with its foot, heel rocker and toe-off
    lead, as the playback node makes them)."""
    from gait_mpc.double_support import landing_plans

    return landing_plans(schedule.plans, schedule.hip_velocity, schedule.fd_stance_rates,
                         mpc.ds, rocker=mpc.rocker,
                         toe_off_lead_s=mpc.ds_settings.toe_off_lead_s,
                         toe_off_lead_fraction=mpc.ds_settings.toe_off_lead_fraction)

Z_NEAR = np.array([0.05, 0.0, -0.1, 0.05, -0.4])
"""A single-support posture with the swing ankle about 3 cm above the ground (rad)."""


def nearby_plan(duration_s: float = 0.3, delta: float = 0.15) -> StepPlan:
    """From rest at ``Z_NEAR`` to the swing leg moved forward by ``delta`` rad, at rest."""
    z0 = Z_NEAR.copy()
    zT = z0 + np.array([0.0, 0.0, delta, 0.0, delta])
    return StepPlan(index=0, stance=Stance.RIGHT, t_start_s=0.0, duration_s=duration_s,
                    t_toe_off_s=0.0, z0=z0, zT=zT, dz0=np.zeros(5), dzT=np.zeros(5))


class LinearModel:
    """The linearised single-support model ``B1 z'' + g A z = C w`` (DESIGN section 5) with
    the nonlinear kinematics, exposing the functions the MPC and the plant use."""

    def __init__(self, base) -> None:
        B1, A = linearisation(base.params)
        g = base.params.g
        z = ca.SX.sym('z', 5)
        dz = ca.SX.sym('dz', 5)
        a = ca.SX.sym('a', 5)
        w = ca.SX.sym('w', 6)
        x = ca.SX.sym('x', 10)
        C6 = np.asarray(base.f_input_matrix(np.zeros(5)))[:, :6]
        self.params = base.params
        self.B1 = B1
        self.f_inverse = ca.Function('inv_lin', [z, dz, a],
                                     [ca.mtimes(B1, a) + g * ca.mtimes(A, z)])
        acc = ca.solve(ca.DM(B1), ca.mtimes(C6, w) - g * ca.mtimes(A, z))
        self.f_forward = ca.Function('fwd_lin', [z, dz, w], [acc])
        acc_x = ca.substitute(acc, z, x[:5])
        self.f_ode = ca.Function('ode_lin', [x, w], [ca.vertcat(x[5:], acc_x)])
        self.f_input_matrix = base.f_input_matrix
        self.f_swing_ankle = base.f_swing_ankle
        self.f_mass_matrix = ca.Function('B1', [z], [ca.DM(B1)])
        self.f_bias = ca.Function('h_lin', [z, dz], [g * ca.mtimes(A, z)])
        self._base = base

    def energy(self, z, dz):
        return self._base.energy(z, dz)

    def joint_positions(self, z, stance_ankle_xy=(0.0, 0.0)):
        return self._base.joint_positions(z, stance_ankle_xy)
