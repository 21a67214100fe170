"""The stated uncertainty set of an arm's gravity, and its worst case on the base parameters.

The set (scenario `uncertainty`, kind stated): every moving link's standard gravity parameters
pi_j = |g| (m_b, m_b c_b) anywhere in [pi0_j - delta |pi0_j|, pi0_j + delta |pi0_j|] (delta =
link_parameter_band), and a payload, a point mass m in [0, m_max] on the tool's body whose centre
of mass c lies within r (payload_com_radius) of the tool point p_t: it adds |g| (m, m c) to that
body's pi. The base parameters are linear in pi, theta = P pi (RobotModel.gravity_basis), so over
the set each theta_l lies in an interval, computed exactly as the sum of the intervals of its
independent parts:

    links:   P_l pi0 +- delta sum_j |P_lj| |pi0_j|
    payload: m |g| (u_l + w_l . d), m in [0, m_max], |d| <= r,  u_l = P_l,m + P_l,h . p_t, w_l = P_l,h
             in [m_max |g| min(0, u_l - r |w_l|), m_max |g| max(0, u_l + r |w_l|)]

(P_l,m and P_l,h: the columns of the tool body's mass and first moment; p_t in that body's frame).
Each interval's end is reached by a member of the set (a box corner, a payload at full mass with
its centre of mass along w_l), so the worst case is exact, not a bound on it.
"""

from __future__ import annotations

import numpy as np

from bounded_force.arm_model import GRAVITY_VECTOR


def base_parameter_intervals(robot, config) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of every base parameter of `robot` over the set of `config` (UncertaintyConfig)."""
    basis = robot.gravity_basis
    P, pi0 = np.asarray(basis.projection), robot.nominal_parameters()
    centre = P @ pi0
    spread = float(config.link_parameter_band) * (np.abs(P) @ np.abs(pi0))
    low, high = centre - spread, centre + spread
    if config.payload_mass_max > 0:
        b = tool_body_position(robot)
        col = 4 * b
        p_t = np.asarray(robot.tool_frame.GetFixedPoseInBodyFrame().translation())
        w = P[:, col + 1:col + 4]
        u = P[:, col] + w @ p_t
        reach = float(config.payload_com_radius) * np.linalg.norm(w, axis=1)
        g = float(np.linalg.norm(GRAVITY_VECTOR)) * float(config.payload_mass_max)
        low = low + g * np.minimum(0.0, u - reach)
        high = high + g * np.maximum(0.0, u + reach)
    return low, high


def worst_case(robot, config) -> np.ndarray:
    """max |theta_l| over the set, per base parameter."""
    low, high = base_parameter_intervals(robot, config)
    return np.maximum(np.abs(low), np.abs(high))


def covers(robot, config) -> bool:
    """Whether `config` (an UncertaintyConfig, or None) states a set for `robot`: kind stated, on
    an arm other than the paper's (which keeps Table 1's bounds)."""
    return config is not None and config.kind == "stated" and not robot.is_paper_arm


STATED_BOUND_MARGIN = 0.01  # M_a = 1.01 x the set's worst |theta_l|: Eq. (10) is strict


def gravity_bounds(robot, config) -> np.ndarray:
    """Eq. (10)'s M_a of the base gravity parameters for the set: just above its worst case."""
    return (1 + STATED_BOUND_MARGIN) * worst_case(robot, config)


def tool_body_position(robot) -> int:
    """The index, in robot.bodies, of the body the tool frame is fixed on."""
    index = robot.tool_frame.body().index()
    return next(k for k, body in enumerate(robot.bodies) if body.index() == index)
