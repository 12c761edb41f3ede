"""The Trajectory Generation module (Fig. 2, Section 4.2) as a Drake system, thin over
:mod:`canopies_drake.trajectory`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from canopies_drake.joint_order import SIDES
from canopies_drake.systems import SharedWhenCopied
from canopies_drake.trajectory import MotionLimits, PoseTrajectory, TrajectoryRequest

__all__ = ["TrajectoryGenerator", "TrajectoryRequest", "MotionLimits"]


@dataclass(frozen=True)
class _ArmState(SharedWhenCopied):
    """One arm's abstract state; replaced, never mutated, so contexts stay independent while
    sharing it: a copy is the state itself, which spares Drake a deep copy of the trajectory at
    every update. Its trajectory owns its arrays (PoseTrajectory copies what it is given)."""

    initialized: bool
    request_id: int  # the request being executed (0: none yet)
    finished_id: int  # the last request whose trajectory was completed before this one
    trajectory: PoseTrajectory


def _hold(p, quat, t) -> PoseTrajectory:
    return PoseTrajectory(p, quat, [], t0=t)


class TrajectoryGenerator(LeafSystem):
    """Desired end-effector poses, velocities and accelerations of the arms, in W.

    .. code-block:: yaml

        name: trajectory_generator
        input_ports:
        - X_WE_measured_left
        - goal_left
        - X_WE_measured_right
        - goal_right
        output_ports:
        - X_WE_desired_left
        - pose_desired_left
        - V_WE_desired_left
        - A_WE_desired_left
        - segment_done_left
        - X_WE_desired_right
        - pose_desired_right
        - V_WE_desired_right
        - A_WE_desired_right
        - segment_done_right

    (ports per side in ``sides``; E is the frame ``{side}_tcp``.)

    * ``X_WE_measured_{side}`` (abstract RigidTransform, must be connected) is read at the
      first update (initialization event), so the desired pose starts where the tool is, and
      when a request says ``from_measured`` (after hand-guiding).
    * ``goal_{side}`` (abstract :class:`~canopies_drake.trajectory.TrajectoryRequest`, optional)
      is read every ``period`` [s]. A request whose ``request_id`` is nonzero and differs from
      the one being executed starts a :class:`~canopies_drake.trajectory.PoseTrajectory`
      through its waypoints at the update's time, from the *current desired* pose (its limits,
      or the system's ``limits`` when None); id 0 or the same id keeps going. A request that
      interrupts a motion keeps the desired pose continuous but starts at rest: the desired
      velocity steps from its current value (at most the limits) to zero and the new motion
      accelerates from there; the admittance sees one velocity step, no pose jump.
    * ``X_WE_desired_{side}`` (abstract RigidTransform), ``pose_desired_{side}`` (7: p [m],
      quaternion [w, x, y, z]), ``V_WE_desired_{side}`` (6: [v; ω], m/s, rad/s) and
      ``A_WE_desired_{side}`` (6: [a; α], m/s², rad/s²) evaluate the trajectory at the
      context's time (not sample-held), and depend on no input (no algebraic loops).
    * ``segment_done_{side}`` (2): [1 if no motion is under way else 0, id of the last request
      whose trajectory was completed (0 if none)]; while request n moves it reads [0, previous
      completed id], from its end on [1, n].

    Before the initialization event (a context never handed to a Simulator) the outputs hold
    the identity pose.
    """

    def __init__(
        self,
        sides: tuple[str, ...] = SIDES,
        period: float = 0.01,
        limits: MotionLimits | None = None,
    ):
        super().__init__()
        sides = tuple(sides)
        if not sides or any(s not in SIDES for s in sides) or len(set(sides)) != len(sides):
            raise ValueError(f"sides must be distinct entries of {SIDES}, got {sides!r}")
        if not period > 0.0:
            raise ValueError(f"period must be positive [s], got {period!r}")
        self._sides = sides
        self._limits = MotionLimits() if limits is None else limits
        self._limits.validate()
        identity = _ArmState(False, 0, 0, _hold(np.zeros(3), [1.0, 0.0, 0.0, 0.0], 0.0))
        self._state, self._slot, self._measured, self._goal = {}, {}, {}, {}
        for side in sides:
            self._state[side] = self.DeclareAbstractState(AbstractValue.Make(identity))
            self._slot[side] = int(self._state[side])  # the plain int, for the hot accessors
            self._measured[side] = self.DeclareAbstractInputPort(
                f"X_WE_measured_{side}", AbstractValue.Make(RigidTransform())
            )
            self._goal[side] = self.DeclareAbstractInputPort(
                f"goal_{side}", AbstractValue.Make(TrajectoryRequest())
            )
        # Per side, the trajectory at the context's time, evaluated once for all its ports.
        self._reference = {}
        for side in sides:
            now = {self.time_ticket(), self.abstract_state_ticket(self._state[side])}
            self._reference[side] = self.DeclareCacheEntry(
                f"reference_{side}",
                ValueProducer(
                    allocate=lambda: AbstractValue.Make(()),
                    calc=lambda c, value, s=side: value.set_value(self._evaluate(c, s)),
                ),
                now,
            )
            reference = {self.cache_entry_ticket(self._reference[side].cache_index())}
            self.DeclareAbstractOutputPort(
                f"X_WE_desired_{side}",
                lambda: AbstractValue.Make(RigidTransform()),
                lambda c, out, s=side: out.set_value(self._calc_transform(c, s)),
                reference,
            )
            for name, size, calc, deps in (
                ("pose_desired", 7, self._calc_pose, reference),
                ("V_WE_desired", 6, self._calc_velocity, reference),
                ("A_WE_desired", 6, self._calc_acceleration, reference),
                ("segment_done", 2, self._calc_done, now),
            ):
                self.DeclareVectorOutputPort(
                    f"{name}_{side}",
                    BasicVector(size),
                    lambda c, out, s=side, f=calc: out.SetFromVector(f(c, s)),
                    deps,
                )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._update)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)

    def _arm(self, context, side) -> _ArmState:
        return context.get_abstract_state(self._slot[side]).get_value()

    def _update(self, context, state):
        t = context.get_time()
        for side in self._sides:
            arm = self._arm(context, side)
            if not arm.initialized:
                port = self._measured[side]
                if not port.HasValue(context):
                    raise RuntimeError(
                        f"TrajectoryGenerator: input port X_WE_measured_{side} is not connected;"
                        " the desired pose starts from the measured one"
                    )
                X_WE = port.Eval(context)
                quat = X_WE.rotation().ToQuaternion().wxyz()
                arm = _ArmState(True, 0, 0, _hold(X_WE.translation(), quat, t))
            goal = self._goal[side]
            request = goal.Eval(context) if goal.HasValue(context) else None
            if request is not None and request.request_id not in (0, arm.request_id):
                p, quat, _, _ = arm.trajectory.evaluate(t)
                if request.from_measured:
                    X_WE = self._measured[side].Eval(context)
                    p, quat = X_WE.translation(), X_WE.rotation().ToQuaternion().wxyz()
                finished = (
                    arm.request_id
                    if arm.request_id != 0 and arm.trajectory.done(t)
                    else arm.finished_id
                )
                limits = self._limits if request.limits is None else request.limits
                try:
                    trajectory = PoseTrajectory(p, quat, request.waypoints, limits, t)
                except ValueError as error:
                    raise ValueError(f"goal_{side} request {request.request_id}: {error}") from None
                arm = _ArmState(True, int(request.request_id), finished, trajectory)
            state.get_mutable_abstract_state(self._slot[side]).set_value(arm)

    def _evaluate(self, context, side):
        return self._arm(context, side).trajectory.evaluate(context.get_time())

    def _calc_transform(self, context, side) -> RigidTransform:
        p, quat, _, _ = self._reference[side].Eval(context)
        return RigidTransform(RotationMatrix(Quaternion(quat)), p)

    def _calc_pose(self, context, side) -> np.ndarray:
        p, quat, _, _ = self._reference[side].Eval(context)
        return np.concatenate((p, quat))

    def _calc_velocity(self, context, side) -> np.ndarray:
        return self._reference[side].Eval(context)[2]

    def _calc_acceleration(self, context, side) -> np.ndarray:
        return self._reference[side].Eval(context)[3]

    def _calc_done(self, context, side) -> np.ndarray:
        arm = self._arm(context, side)
        if arm.trajectory.done(context.get_time()):
            return np.array([1.0, float(arm.request_id or arm.finished_id)])
        return np.array([0.0, float(arm.finished_id)])
