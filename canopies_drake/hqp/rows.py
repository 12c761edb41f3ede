"""What every task shares: the rows it returns, its base class and the per-tick inputs.

Tasks (:mod:`canopies_drake.hqp.tasks`, :mod:`~canopies_drake.hqp.limits`,
:mod:`~canopies_drake.hqp.admittance`) turn a :class:`~canopies_drake.kinematics.KinematicState`
and a :class:`TaskInputs` into :class:`Rows` over the 18 commanded velocities; they know
nothing of solvers, and the cascade only stacks rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from canopies_drake.kinematics import KinematicState

#: Measured-layout index of each commanded velocity's joint (base v has none: −1).
COMMAND_TO_MEASURED = np.array([-1, 2] + list(range(3, 19)))


class Rows:
    """QP rows ``lower <= A q̇ <= upper`` of one task, with its CBF values when it has any:
    ``h`` (m or rad, one per row) and ``h_min``, the threshold each h is measured above.
    ``weight`` is the rows' slack weight within their level (Q_w of Eq. 10; 1 by default);
    ``cost`` (18 or None) adds ``diag(cost)`` to the level's joint-velocity cost Q_i of
    Eq. (10), a regularisation that, unlike a row, binds no level below."""

    __slots__ = ("A", "lower", "upper", "h", "h_min", "weight", "cost")

    def __init__(self, A, lower, upper, h=None, h_min=None, weight=1.0, cost=None):
        self.A, self.lower, self.upper, self.h, self.h_min = A, lower, upper, h, h_min
        self.weight, self.cost = weight, cost


@dataclass
class EndEffectorReference:
    """Desired pose, velocity [v; ω] and acceleration [a; α] of one end effector, in W."""

    p: np.ndarray
    quaternion_wxyz: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(6))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(6))


@dataclass
class TaskInputs:
    """Per-tick inputs of the tasks.

    ``wrench_W`` is h_ext per side, [f; τ] (N, N·m) applied to the tool, in W, at the TCP;
    ``ee_velocity_previous`` is v(t − T) per side, [v; ω] in W (the previous tick's commanded
    end-effector velocity); ``posture`` and ``posture_rate`` are q_d and q̇_d of the 16 torso
    and arm joints; ``previous_qdot`` is the previous tick's 18 commands (the rate limit of
    :class:`~canopies_drake.hqp.limits.JointLimits`; None: from rest); ``head_rate`` is the
    head's measured pan and tilt rate [rad/s] (the self-collision rows' moving head; None: still);
    ``midpoint`` is the kinematic state half a tick ahead along the previous command (the tool
    speed cap bounds the motion over the whole tick with it; None: not computed).
    """

    references: dict[str, EndEffectorReference] = field(default_factory=dict)
    wrench_W: dict[str, np.ndarray] = field(default_factory=dict)
    ee_velocity_previous: dict[str, np.ndarray] = field(default_factory=dict)
    posture: np.ndarray | None = None
    posture_rate: np.ndarray | None = None
    previous_qdot: np.ndarray | None = None
    head_rate: np.ndarray | None = None
    midpoint: KinematicState | None = None


class Task:
    """A task: ``rows(state, inputs)`` returns its :class:`Rows`; ``name`` labels diagnostics.
    A task whose rows depend on which tools are hand-guided has ``set_guided(side, guided)``."""

    name = "task"
    #: Whether the rows carry CBF values ``h`` (every tick's, reported even in a stop).
    has_barrier = False

    def rows(self, state: KinematicState, inputs: TaskInputs) -> Rows:
        raise NotImplementedError
