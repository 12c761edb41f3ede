"""Simulated wrist force/torque sensors, read from the F/T weld joints' reaction wrenches.

Convention (what the controller consumes): ``wrench_S_{side}`` = [f; τ] (N, N·m) is the wrench
that the tool exerts on the wrist, expressed in the sensor frame S (the tool side of the
``{side}_wrist_ft_joint`` weld, S = ``{side}_tool_link``) about S's origin. Drake's reaction
output gives the opposite, the wrench on the tool (child) at the joint's child frame, so the
sensor reads its negative. At rest the sensor reads the tool's (and any held payload's) weight,
pointing down; a push F on the tool adds +F. After payload compensation, what remains is the
external wrench applied to the tool, which makes a push move the tool the way it is pushed.

A constant bias and white Gaussian noise (one independent draw per sensor every
``sample_period``) are added. The draws are counter-based: sample n of sensor i is row
n mod 1024 of the (1024 x 6) block ⌊n / 1024⌋ that a Philox generator keyed (seed, i) and set
to that block's counter produces, so a run is repeatable from its context alone (the time),
and a block is drawn once and reused for its 1024 samples.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem, ValueProducer

from canopies_drake.joint_order import SIDES
from canopies_drake.station_config import WristFTConfig

#: Noise samples drawn at once per sensor (one Philox counter value per block).
NOISE_BLOCK = 1024


class WristForceTorqueSensors(LeafSystem):
    """Both wrist F/T sensors.

    .. code-block:: yaml

        name: wrist_ft_sensors
        input_ports:
        - reaction_forces
        output_ports:
        - wrench_S_left
        - wrench_S_right

    Both sensors' noise-free readings come from one evaluation of the reaction forces per plant
    state (a cache entry that both outputs read); each output adds its noise at the time.
    """

    def __init__(self, plant: MultibodyPlant, robot_instance, config: WristFTConfig):
        super().__init__()
        self._joints = [
            int(plant.GetJointByName(f"{s}_wrist_ft_joint", robot_instance).index()) for s in SIDES
        ]
        self._bias = np.asarray(config.bias, float)
        self._std = np.array([config.force_noise_std] * 3 + [config.torque_noise_std] * 3)
        self._period = config.sample_period
        self._seed = config.seed
        self._noisy = bool(self._std.any())
        self._block = None  # (block index, NOISE_BLOCK x sensor x 6 scaled draws)
        self._reactions = self.DeclareAbstractInputPort(
            "reaction_forces", AbstractValue.Make([SpatialForce()])
        )
        self._readings = self.DeclareCacheEntry(
            "noise_free_readings",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros((len(SIDES), 6))),
                calc=self._calc_readings,
            ),
            {self.input_port_ticket(self._reactions.get_index())},
        )
        ticket = {self.time_ticket(), self.cache_entry_ticket(self._readings.cache_index())}
        for i, side in enumerate(SIDES):
            self.DeclareVectorOutputPort(
                f"wrench_S_{side}",
                6,
                lambda context, out, i=i: self._calc_wrench(context, out, i),
                ticket,
            )

    def _noise(self, time: float) -> np.ndarray:
        """Both sensors' noise (2 x 6) at ``time``."""
        sample = int(np.floor(time / self._period + 1e-9))
        block, row = divmod(sample, NOISE_BLOCK)
        if self._block is None or self._block[0] != block:
            draws = [
                np.random.Generator(
                    np.random.Philox(key=[self._seed, sensor], counter=[0, block, 0, 0])
                ).standard_normal((NOISE_BLOCK, 6))
                for sensor in range(len(SIDES))
            ]
            self._block = (block, self._std * np.stack(draws, axis=1))
        return self._block[1][row]

    def _calc_readings(self, context, value):
        reactions = self._reactions.Eval(context)
        # [τ; f] on the tool, per sensor; the reading is −[f; τ].
        coeffs = np.array([reactions[joint].get_coeffs() for joint in self._joints])
        value.set_value(self._bias - np.concatenate((coeffs[:, 3:], coeffs[:, :3]), axis=1))

    def _calc_wrench(self, context, output, sensor):
        reading = self._readings.Eval(context)[sensor]
        if self._noisy:
            reading = reading + self._noise(context.get_time())[sensor]
        output.SetFromVector(reading)
