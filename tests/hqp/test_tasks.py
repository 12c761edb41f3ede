"""Tasks on the robot model: Jacobians match finite differences of the task functions, signs
make physical sense, and the CBFs keep h >= 0 while a lower level pushes against them."""

import numpy as np
import pytest

from canopies_drake.controller_config import load_controller_config
from canopies_drake.hqp.admittance import _smallest_singular_value_below
from canopies_drake.hqp.hierarchy import build_hierarchy, load_hierarchy_config
from canopies_drake.hqp.solver import HierarchicalQP, Level
from canopies_drake.hqp.tasks import (
    Admittance,
    EndEffectorReference,
    Posture,
    SelfCollisions,
    TaskInputs,
)
from canopies_drake.joint_order import MEASURED_JOINTS, arm_slice
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.kinematics import integrate_command as advance
from canopies_drake.robot_config import ObstacleConfig, load_robot_config
from canopies_drake.robot_model import home_positions
from canopies_drake.spatial import orientation_error, rotation_to_quaternion

DT = 1e-6


@pytest.fixture(scope="module")
def robot():
    return load_robot_config()


@pytest.fixture(scope="module")
def kin(robot):
    return RobotKinematics(robot)


def random_q(robot, rng):
    q = home_positions(robot, (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3)))
    q[3:] += rng.uniform(-0.3, 0.3, 16)
    return q


def hierarchy(robot, kin, name="figure11_admittance_posture"):
    return build_hierarchy(
        load_hierarchy_config(name),
        robot,
        load_controller_config(),
        kin.point_names,
        home_positions(robot)[3:],
    )


def test_kinematics_jacobians_match_finite_differences(robot, kin):
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, u = random_q(robot, rng), rng.normal(size=18)
        s0, s1 = kin.compute(q), kin.compute(advance(q, u, DT))
        np.testing.assert_allclose((s1.p_W - s0.p_W) / DT, s0.J_W @ u, atol=1e-5)
        for name, F in s0.frames.items():
            dR = (s1.frames[name].R_W @ F.R_W.T - np.eye(3)) / DT
            omega = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
            np.testing.assert_allclose((s1.frames[name].p_W - F.p_W) / DT, F.J_W[:3] @ u, atol=1e-5)
            np.testing.assert_allclose(omega, F.J_W[3:] @ u, atol=1e-5)


def test_head_jacobians_match_finite_differences(robot, kin):
    """J_head maps the head's pan/tilt rates to the points' velocities; only head points move."""
    rng = np.random.default_rng(4)
    for _ in range(3):
        q, head, rate = random_q(robot, rng), rng.uniform(-0.5, 0.5, 2), rng.normal(size=2)
        s0, s1 = kin.compute(q, head), kin.compute(q, head + DT * rate)
        np.testing.assert_allclose((s1.p_W - s0.p_W) / DT, s0.J_head @ rate, atol=1e-5)
        moved = [n for n, J in zip(kin.point_names, s0.J_head, strict=True) if np.any(J)]
        assert moved and all(n.startswith("head") for n in moved), moved


def test_self_collision_rows_account_for_the_heads_own_motion(robot, kin):
    """With the head's rate, the bound is on the total rate: A q̇ >= −φ h − ḣ_head, ḣ_head the
    finite-difference rate of h as the head alone moves (lag 0 here)."""
    task = hierarchy(robot, kin).task("self_collisions")
    task.lag = 0.0
    rng = np.random.default_rng(5)
    q, head, rate = random_q(robot, rng), np.array([0.2, 0.3]), np.array([0.8, -0.5])
    s0 = kin.compute(q, head)
    still = task.rows(s0, TaskInputs())
    moving = task.rows(s0, TaskInputs(head_rate=rate))
    h_rate = (task.rows(kin.compute(q, head + DT * rate), TaskInputs()).h - still.h) / DT
    assert np.abs(h_rate).max() > 0.01  # the head pairs do move
    np.testing.assert_allclose(moving.lower, still.lower - h_rate, atol=1e-5)


def _drake_context(kin, q):
    """A context of the kinematics' own plant at measured positions q (19)."""
    from canopies_drake.joint_order import MEASURED_JOINTS

    plant = kin.plant
    context = plant.CreateDefaultContext()
    positions = plant.GetPositions(context)
    for name, value in zip(MEASURED_JOINTS, q, strict=True):
        positions[plant.GetJointByName(name).position_start()] = value
    plant.SetPositions(context, positions)
    return plant, context


def test_kinematics_match_drake_poses_and_jacobians(robot, kin):
    from pydrake.multibody.tree import JacobianWrtVariable

    rng = np.random.default_rng(2)
    for _ in range(3):
        q = random_q(robot, rng)
        s = kin.compute(q)
        plant, context = _drake_context(kin, q)
        for name, F in s.frames.items():
            X = plant.GetFrameByName(name).CalcPoseInWorld(context)
            np.testing.assert_allclose(F.R_W, X.rotation().matrix(), atol=1e-12)
            np.testing.assert_allclose(F.p_W, X.translation(), atol=1e-12)
        for point in robot.safety.points:
            frame = plant.GetFrameByName(point.frame)
            p = plant.CalcPointsPositions(
                context, frame, np.asarray(point.offset)[:, None], plant.world_frame()
            )[:, 0]
            np.testing.assert_allclose(s.point(point.name).p_W, p, atol=1e-12)
        frame = plant.GetFrameByName("left_tcp")
        J = plant.CalcJacobianSpatialVelocity(
            context,
            JacobianWrtVariable.kV,
            frame,
            np.zeros(3),
            plant.world_frame(),
            plant.world_frame(),
        )
        # Drake's plant v here: base x, y, yaw, torso yaw, lift, head 2, left arm 7, ...
        left = J[:, 7:14]
        np.testing.assert_allclose(s.frames["left_tcp"].J_W[3:, 4:11], left[:3], atol=1e-12)
        np.testing.assert_allclose(s.frames["left_tcp"].J_W[:3, 4:11], left[3:], atol=1e-12)
        assert not s.frames["left_tcp"].J_W[:, 11:].any()  # the right arm never moves the left tool


@pytest.mark.parametrize("task_name", ["joint_limits", "virtual_walls", "self_collisions"])
def test_cbf_rows_are_the_rate_of_h(robot, kin, task_name):
    """A u = ḣ: the CBF row's Jacobian is the derivative of h, with the sign that keeps h >= 0."""
    task = hierarchy(robot, kin).task(task_name)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, u = random_q(robot, rng), rng.normal(size=18)
        r0 = task.rows(kin.compute(q), TaskInputs())
        r1 = task.rows(kin.compute(advance(q, u, DT)), TaskInputs())
        finite = np.isfinite(r0.h)
        rate = (r1.h[finite] - r0.h[finite]) / DT
        if task_name == "joint_limits":  # h is the distance to the nearer limit: ±q̇
            np.testing.assert_allclose(np.abs(rate), np.abs(u[finite]), atol=1e-5)
        else:
            np.testing.assert_allclose(rate, (r0.A @ u)[finite], atol=1e-5)
            # Enforced cbf_margin inside the threshold; the reported h is the true one.
            assert task.margin == load_controller_config().cbf_margin > 0
            np.testing.assert_allclose(r0.lower, -task.gain * (r0.h - task.margin))


def test_point_box_distance_and_jacobian(robot, kin):
    """The point–box primitive: distance to the box surface and its rate."""
    box = ObstacleConfig(name="torso_box", kind="box", frame="base_link", size=[0.3, 0.4, 0.5])
    points = list(kin.point_names)
    task = SelfCollisions([box], [("torso_box", ["left_tool", "right_elbow"], 0.1)], points, 5.0)
    rng = np.random.default_rng(4)
    q, u = random_q(robot, rng), rng.normal(size=18)
    s0 = kin.compute(q)
    r0 = task.rows(s0, TaskInputs())
    F = s0.frames["base_link"]
    for k, name in enumerate(["left_tool", "right_elbow"]):
        local = F.R_W.T @ (s0.point(name).p_W - F.p_W)
        outside = np.maximum(np.abs(local) - [0.15, 0.2, 0.25], 0.0)
        assert r0.h[k] + 0.1 == pytest.approx(np.linalg.norm(outside))
    r1 = task.rows(kin.compute(advance(q, u, DT)), TaskInputs())
    np.testing.assert_allclose((r1.h - r0.h) / DT, r0.A @ u, atol=1e-5)


def test_orientation_error_points_from_actual_to_desired():
    R = np.eye(3)
    angle = 0.2
    q_d = np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])  # +0.2 rad about z
    np.testing.assert_allclose(orientation_error(q_d, R), [0, 0, np.sin(angle / 2)], atol=1e-12)
    # Quaternion sign does not matter: −q is the same orientation.
    np.testing.assert_allclose(orientation_error(-q_d, R), [0, 0, np.sin(angle / 2)], atol=1e-12)


def test_admittance_moves_the_tool_the_way_it_is_pushed(robot, kin):
    """Zero reference error, a push f on the tool: the commanded tool velocity is along f."""
    q = home_positions(robot)
    s = kin.compute(q)
    F = s.frames["right_tcp"]
    ref = EndEffectorReference(F.p_W.copy(), rotation_to_quaternion(F.R_W))
    for cls_name in ("admittance", "hand_guiding"):
        task = hierarchy(
            robot,
            kin,
            "figure8_hand_guiding" if cls_name == "hand_guiding" else "figure10_admittance",
        ).task(cls_name)
        push = np.array([0.0, 10.0, 0.0, 0.0, 0.0, 0.0])
        rows = task.rows(
            s, TaskInputs(references={"left": ref, "right": ref}, wrench_W={"right": push})
        )
        # Solve the equality rows alone (least squares) and look at the right tool's velocity.
        qdot = np.linalg.lstsq(rows.A, rows.lower, rcond=None)[0]
        v = F.J_W @ qdot
        assert v[1] > 0 and abs(v[0]) < 1e-6 * abs(v[1]) + 1e-9
        # One tick of the discretised admittance: (K_m/T + K_d) v = f.
        K_m, K_d, _ = task.gains["right"]
        assert v[1] == pytest.approx(10.0 / (K_m[1] / task.period + K_d[1]), rel=1e-6)
    assert isinstance(task, Admittance)


def test_posture_turns_the_base_back_to_its_parked_heading():
    home = np.zeros(16)
    still = Posture(np.ones(16), home)
    parked = Posture(np.ones(16), home, base_yaw=3.0, base_yaw_gain=0.5)

    class State:
        q = np.r_[0.0, 0.0, -3.0, np.zeros(16)]  # 0.283 rad past -pi from the parked 3.0

    assert still.rows(State, TaskInputs()).lower[:2].tolist() == [0.0, 0.0]
    rows = parked.rows(State, TaskInputs())
    # The short way round: 3.0 - (-3.0) wraps to 6.0 - 2 pi = -0.283 rad.
    assert rows.lower[1] == pytest.approx(0.5 * (6.0 - 2 * np.pi))
    assert rows.upper[1] == rows.lower[1] and rows.lower[0] == 0.0


def test_a_tracked_arm_is_damped_only_near_a_singularity(robot, kin):
    """The right arm stretched toward its elbow singularity (joint 4 → 0), its reference 1 cm
    off, only its arm free: exact rows ask for rates growing as 1/σ, the variable damping keeps
    them bounded; away from the singularity the rows stay exact (module docstring)."""
    controller = load_controller_config()
    elbow = MEASURED_JOINTS.index("right_arm_4")
    held = np.setdiff1d(np.arange(18), np.arange(18)[arm_slice("right")])

    def solve(threshold, q):
        controller.singularity_threshold = threshold
        task = build_hierarchy(
            load_hierarchy_config("figure10_admittance"),
            robot,
            controller,
            kin.point_names,
            home_positions(robot)[3:],
        ).task("admittance")
        s = kin.compute(q)
        refs = {
            side: EndEffectorReference(F.p_W.copy(), rotation_to_quaternion(F.R_W))
            for side, F in ((side, s.frames[f"{side}_tcp"]) for side in ("left", "right"))
        }
        refs["right"].p = refs["right"].p + [0.0, -0.01, -0.01]
        rows = task.rows(s, TaskInputs(references=refs))
        levels = [
            Level.box(18, 0.0, 0.0, "held", index=held),
            Level(rows.A, rows.lower, rows.upper, "admittance", rows.weight, rows.cost),
        ]
        sigma = np.linalg.svd(s.frames["right_tcp"].J_W[:, arm_slice("right")])[1][-1]
        return HierarchicalQP(18).solve(levels).qdot, rows.cost, sigma

    q = home_positions(robot)
    for bend in (-1.6, -0.3):  # home, and bent enough: σ above the threshold
        q[elbow] = bend
        damped, cost, sigma = solve(0.02, q)
        exact, _, _ = solve(0.0, q)
        assert sigma > 0.02 and cost is None
        np.testing.assert_allclose(damped, exact, atol=1e-12)
    lam = controller.singularity_damping
    for bend in (-0.02, -0.005):
        q[elbow] = bend
        damped, cost, sigma = solve(0.02, q)
        exact, _, _ = solve(0.0, q)
        assert sigma < 0.003
        # ~ 1 cm / σ per tick, bounded only by the solver's own δ (λ = sqrt(δ / 2) on m/s rows)
        assert np.abs(exact).max() > 0.5
        assert np.abs(damped).max() < 0.05
        # Damped least squares on the right arm's joints alone (the left arm is far from
        # singular): Q_i += 2 λ² there (the rows are scaled to m/s, hqp.admittance).
        lam_here = lam * np.sqrt(1 - (sigma / 0.02) ** 2)
        np.testing.assert_allclose(cost[arm_slice("right")], 2 * lam_here**2)
        np.testing.assert_array_equal(np.delete(cost, np.arange(18)[arm_slice("right")]), 0.0)


def test_smallest_singular_value_below_matches_svd():
    """The Cholesky screen reports σ_min exactly when it is below the threshold, else inf."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        V, _ = np.linalg.qr(rng.normal(size=(7, 7)))
        sigma = np.sort(10.0 ** rng.uniform(-4, 0, 6))[::-1]
        J = U @ np.hstack([np.diag(sigma), np.zeros((6, 1))]) @ V.T
        for eps in (0.5 * sigma[-1], 2.0 * sigma[-1]):
            found = _smallest_singular_value_below(J, eps)
            if sigma[-1] < eps:
                assert found == pytest.approx(sigma[-1], rel=1e-6, abs=1e-9)
            else:
                assert found == np.inf
    # A column slice (not contiguous), as the task passes it, and an exactly singular J.
    J = rng.normal(size=(6, 18))
    J[:, 3:10][:, 6] = 0.0
    J[:, 3:10][5] = J[:, 3:10][4]
    assert _smallest_singular_value_below(J[:, 3:10], 0.02) == pytest.approx(0.0, abs=1e-7)
