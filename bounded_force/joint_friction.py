"""Joint friction of a real arm's drive: the plant's, never a controller's model.

Per joint i, the torque the drive must add to overcome friction at speed qdot_i (it acts on
the joint as -tau_f,i, against the motion):

    tau_f,i = A_i / (1 + exp(-alpha_i (qdot_i + phi_i))) - A_i / (1 + exp(-alpha_i phi_i))
              + b_i qdot_i + c_i tanh(qdot_i / v_s)

times `scale`. The first line is Gaz et al.'s sigmoid (RA-L 2019, identified on a Panda; the
authors' FrictionTorque.cpp), zero at rest; b is viscous, c Coulomb (tanh-smoothed over v_s).
Every term is nondecreasing in qdot and zero at rest, so friction never adds energy. It adds
to the URDF's <dynamics damping>, which Drake's plant applies itself (docs/arms.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FrictionLaw:
    """The friction of n joints; each array has n entries (zeros where a term is absent)."""

    amplitude: np.ndarray  # A, N m
    steepness: np.ndarray  # alpha, s/rad
    offset: np.ndarray  # phi, rad/s
    viscous: np.ndarray  # b, N m s/rad
    coulomb: np.ndarray  # c, N m
    coulomb_speed: float  # v_s, rad/s
    scale: float = 1.0

    def torque(self, qdot, *, exp=np.exp, tanh=np.tanh) -> list:
        """tau_f(qdot), the torque that overcomes friction (the joint feels -tau_f). `exp` and
        `tanh` are numpy's, or pydrake.symbolic's for the plant's symbolic system."""
        return [self.joint_torque(i, v, exp=exp, tanh=tanh) for i, v in enumerate(qdot)]

    def torques(self, qdot: np.ndarray) -> np.ndarray:
        """tau_f(qdot) of every joint at once, numerically: the same law as joint_torque, as
        arrays (a discrete plant's per-step call; docs/speed.md). An absent term's zero
        coefficients make it zero."""
        A, a, p = self.amplitude, self.steepness, self.offset
        sigmoid = A / (1 + np.exp(-a * (qdot + p))) - A / (1 + np.exp(-a * p))
        return self.scale * (sigmoid + self.viscous * qdot + self.coulomb * np.tanh(qdot / self.coulomb_speed))

    def joint_torque(self, i: int, qdot, *, exp=np.exp, tanh=np.tanh):
        """Joint i's tau_f at qdot (a number, an array of speeds or a symbolic variable)."""
        A, a, p = self.amplitude[i], self.steepness[i], self.offset[i]
        sigmoid = A / (1 + exp(-a * (qdot + p))) - A / (1 + np.exp(-a * p)) if A else 0.0 * qdot
        coulomb = self.coulomb[i] * tanh(qdot / self.coulomb_speed) if self.coulomb[i] else 0.0 * qdot
        return self.scale * (sigmoid + self.viscous[i] * qdot + coulomb)

    def viscous_envelope(self, speed_limits, samples: int = 4000) -> tuple[np.ndarray, np.ndarray]:
        """Per joint, the least and the largest tau_f(qdot) / qdot over 0 < |qdot| <= its speed
        limit: the viscous coefficients between which the joint's friction lies (Property 8's
        f_m and f_M come from these; docs/model.md). Sampled on a grid denser near 0."""
        low, high = [], []
        for i, v_max in enumerate(np.asarray(speed_limits, dtype=float)):
            s = v_max * np.linspace(0, 1, samples + 1)[1:] ** 2
            v = np.concatenate([-s, s])
            ratio = self.joint_torque(i, v) / v
            low.append(ratio.min())
            high.append(ratio.max())
        return np.array(low), np.array(high)
