"""Simulated wrist force/torque sensors, read from the F/T weld joints' reaction wrenches.

Convention (what the controller consumes): ``wrench_S_{side}`` = [f; τ] (N, N·m) is the wrench
that the tool exerts on the wrist, expressed in the sensor frame S (the tool side of the
``{side}_wrist_ft_joint`` weld, S = ``{side}_tool_link``) about S's origin. Drake's reaction
output gives the opposite, the wrench on the tool (child) at the joint's child frame, so the
sensor reads its negative. At rest the sensor reads the tool's (and any held payload's) weight,
pointing down; a push F on the tool adds +F. After payload compensation, what remains is the
external wrench applied to the tool, which makes a push move the tool the way it is pushed.

A constant bias and white Gaussian noise (sampled every ``sample_period``, counter-based from the
seed, so a run is repeatable from its context alone) are added.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem

from canopies_drake.joint_order import SIDES
from canopies_drake.scenarios import WristFTConfig


class WristForceTorqueSensors(LeafSystem):
    """Both wrist F/T sensors.

    .. code-block:: yaml

        name: wrist_ft_sensors
        input_ports:
        - reaction_forces
        output_ports:
        - wrench_S_left
        - wrench_S_right
    """

    def __init__(self, plant: MultibodyPlant, robot_instance, config: WristFTConfig):
        super().__init__()
        self._joints = {
            s: plant.GetJointByName(f"{s}_wrist_ft_joint", robot_instance).index() for s in SIDES
        }
        self._bias = np.asarray(config.bias, float)
        self._std = np.array([config.force_noise_std] * 3 + [config.torque_noise_std] * 3)
        self._period = config.sample_period
        self._seed = config.seed
        self._reactions = self.DeclareAbstractInputPort(
            "reaction_forces", AbstractValue.Make([SpatialForce()])
        )
        for i, side in enumerate(SIDES):
            self.DeclareVectorOutputPort(
                f"wrench_S_{side}",
                6,
                lambda context, out, side=side, i=i: self._calc(context, out, side, i),
            )

    def _noise(self, time: float, sensor: int) -> np.ndarray:
        if not self._std.any():
            return np.zeros(6)
        sample = int(np.floor(time / self._period + 1e-9))
        rng = np.random.Generator(np.random.Philox(key=[self._seed, sensor], counter=sample))
        return self._std * rng.standard_normal(6)

    def _calc(self, context, output, side, sensor):
        F = self._reactions.Eval(context)[int(self._joints[side])]
        wrench = -np.concatenate((F.translational(), F.rotational()))
        output.SetFromVector(wrench + self._bias + self._noise(context.get_time(), sensor))
