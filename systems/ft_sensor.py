"""A 6-axis force/torque sensor between the flange and the tool, as a user's F/T sensor reads it:
the wrench the tool side (the tool, its payload and what touches it) exerts on the flange, in the
sensor frame S about its origin, [f_x, f_y, f_z, t_x, t_y, t_z] (lcmt_force_torque's order),
sampled every period and held, with a constant bias and white noise:

    F_C = (t_C, f_C): the spatial force on the tool at the weld's child frame J, in J
          (MultibodyPlant's reaction_forces port)
    f_S = -R_SJ f_C,   t_S = -(R_SJ t_C + p_SJ x R_SJ f_C)          (the tool on the flange)
    w_k = [f_S; t_S](t_k) + bias + sigma * n_k,  n_k ~ N(0, I), held over [t_k, t_k+1)

Its force_measured port is the 3-D force the controllers get from it (scenario force_source
ft_sensor): the robot's force on the surface in the world frame, the tool side's known weight
taken out (a user's tool compensation, with the mass their model knows; what it does not know,
a payload, stays in the reading):

    f_e = -R_WS f_S - m_tool g_W          (held still: the flange holds the tool side against
                                           its weight and the surface's push -f_e)

The noise of sample k is measurement_noise.GaussianDraws' (seed, stream 2): the scenario's seed
alone sets it. The state output has no feedthrough, so
the reading, which depends on the plant's accelerations, closes no algebraic loop.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.systems.framework import BasicVector, LeafSystem

from bounded_force.systems.measurement_noise import GaussianDraws

class FlangeWrenchSensor(LeafSystem):
    def __init__(self, plant, weld, sensor_frame, *, period: float, bias, sigma, seed: int,
                 tool_weight=(0.0, 0.0, 0.0)):
        """weld: the plant's weld joint whose child body is the tool; sensor_frame: a frame on its
        parent body (the flange); sigma: 6 standard deviations (N, then N m); tool_weight: m_tool
        g_W (N, world frame), the tool side's weight as the user's model knows it."""
        super().__init__()
        if not period > 0:
            raise ValueError(f"the F/T sensor's period must be > 0 s, got {period!r}")
        self._joint_index = int(weld.index())
        self._child = int(weld.child_body().index())
        self._sensor_body = int(sensor_frame.body().index())
        self._X_CJ = weld.frame_on_child().GetFixedPoseInBodyFrame()
        self._X_BS = sensor_frame.GetFixedPoseInBodyFrame()
        self._period, self._draws = float(period), GaussianDraws(seed, stream=2, size=6)
        self._bias, self._sigma = np.asarray(bias, float), np.asarray(sigma, float)
        self._reaction = self.DeclareAbstractInputPort("reaction_forces", AbstractValue.Make([SpatialForce()]))
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareVectorOutputPort("wrench", 6, self._ideal)  # the wrench now, noise-free, no bias
        self._tool_weight = np.asarray(tool_weight, float)
        self._held = self.DeclareDiscreteState(BasicVector(np.zeros(6)))
        self._force = self.DeclareDiscreteState(BasicVector(np.zeros(3)))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._sample)
        self.DeclareStateOutputPort("wrench_measured", self._held)
        self.DeclareStateOutputPort("force_measured", self._force)

    def _sensor_pose(self, context):
        return self._poses.Eval(context)[self._sensor_body] @ self._X_BS

    def wrench(self, context) -> np.ndarray:
        """[f_S; t_S] of the module's equations at this context."""
        F = self._reaction.Eval(context)[self._joint_index]
        X_SJ = self._sensor_pose(context).inverse() @ self._poses.Eval(context)[self._child] @ self._X_CJ
        R, p = X_SJ.rotation().matrix(), X_SJ.translation()
        f = R @ F.translational()
        return -np.concatenate([f, R @ F.rotational() + np.cross(p, f)])

    def _ideal(self, context, output):
        output.SetFromVector(self.wrench(context))

    def _sample(self, context, discrete_state):
        noise = self._sigma * self._draws.at(int(round(context.get_time() / self._period)))
        reading = self.wrench(context) + self._bias + noise
        discrete_state.get_mutable_vector(self._held).SetFromVector(reading)
        R_WS = self._sensor_pose(context).rotation().matrix()
        discrete_state.get_mutable_vector(self._force).SetFromVector(-R_WS @ reading[:3] - self._tool_weight)
