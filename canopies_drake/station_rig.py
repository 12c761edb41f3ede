"""The simulated station in a simulator of its own, for scripted experiments: the wrist F/T
calibration (:mod:`canopies_drake.ft_calibration`) and tests that drive the station by hand.

Every station input is exported and fixed (to zero until :meth:`StationRig.set`), every station
output is exported, and one wrist F/T filter may be wired to the station (its other input,
``payload_mass_added``, exported and fixed too; its outputs exported under their own names).
The named outputs in ``logged`` are sampled every ``period`` seconds. It sits above the station
and the systems, on the builder's layer.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort
from pydrake.systems.primitives import LogVectorOutput

from canopies_drake.robot_config import RobotConfig
from canopies_drake.scenarios import Scenario
from canopies_drake.station.sim_station import make_simulated_station


class StationRig:
    """The station of ``scenario`` at rest at ``q0`` (measured layout; the scenario's home by
    default), optionally with ``ft_filter`` (a
    :class:`~canopies_drake.systems.ft_filter.WristFTFilter`) on the wrist of ``side``.

    ``logged``: exported output names sampled every ``period`` [s] (:meth:`log`, :meth:`last`).
    """

    def __init__(
        self,
        scenario: Scenario,
        robot: RobotConfig,
        *,
        q0=None,
        ft_filter: LeafSystem | None = None,
        side: str = "left",
        logged=(),
        period: float = 0.002,
    ):
        builder = DiagramBuilder()
        self.station = make_simulated_station(scenario, robot)
        station = builder.AddSystem(self.station.diagram)
        outputs: dict[str, OutputPort] = {}
        for i in range(station.num_input_ports()):
            port = station.get_input_port(i)
            builder.ExportInput(port, port.get_name())
        for i in range(station.num_output_ports()):
            port = station.get_output_port(i)
            outputs[port.get_name()] = port
        self.filter = None
        if ft_filter is not None:
            self.filter = builder.AddSystem(ft_filter)
            builder.Connect(
                station.GetOutputPort(f"wrench_S_{side}"), self.filter.GetInputPort("wrench_S")
            )
            builder.Connect(
                station.GetOutputPort("joint_position_measured"),
                self.filter.GetInputPort("joint_position_measured"),
            )
            added = self.filter.GetInputPort("payload_mass_added")
            builder.ExportInput(added, added.get_name())
            for i in range(self.filter.num_output_ports()):
                port = self.filter.get_output_port(i)
                outputs[port.get_name()] = port
        for name, port in outputs.items():
            builder.ExportOutput(port, name)
        self.loggers = {name: LogVectorOutput(outputs[name], builder, period) for name in logged}
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.inputs = {}
        for i in range(self.diagram.num_input_ports()):
            port = self.diagram.get_input_port(i)
            self.inputs[port.get_name()] = port.FixValue(self.context, np.zeros(port.size()))
        if q0 is not None:
            self.station.set_robot_positions(self.context, q0)
        self.simulator = Simulator(self.diagram, self.context)
        self.simulator.Initialize()

    def set(self, name: str, value) -> None:
        """Sets the fixed value of input ``name``."""
        self.inputs[name].GetMutableData().set_value(np.asarray(value, float))

    def advance(self, dt: float) -> None:
        """Simulates ``dt`` seconds more."""
        self.simulator.AdvanceTo(self.context.get_time() + dt)

    def out(self, name: str) -> np.ndarray:
        """A copy of output ``name`` now."""
        return self.diagram.GetOutputPort(name).Eval(self.context).copy()

    def log(self, name: str, since: float) -> np.ndarray:
        """Samples (n x size) of logged output ``name`` from time ``since`` [s] on."""
        log = self.loggers[name].FindLog(self.context)
        keep = log.sample_times() >= since - 1e-9
        return log.data()[:, keep].T

    def last(self, name: str, duration: float) -> np.ndarray:
        """Samples (n x size) of logged output ``name`` over the last ``duration`` seconds."""
        log = self.loggers[name].FindLog(self.context)
        keep = log.sample_times() > self.context.get_time() - duration + 1e-9
        return log.data()[:, keep].T

    def frame_pose(self, name: str) -> RigidTransform:
        """X_WF of the station plant's frame ``name`` now."""
        plant = self.station.plant
        return plant.GetFrameByName(name).CalcPoseInWorld(plant.GetMyContextFromRoot(self.context))
