"""The independent safety audit (Drake frame poses + plain numpy) agrees with the controller's
own CBF values (numba screw kinematics + task kernels) wherever both are defined."""

import numpy as np

from canopies_drake.controller_config import load_controller_config
from canopies_drake.hqp.hierarchy import build_hierarchy, load_hierarchy_config
from canopies_drake.hqp.tasks import TaskInputs
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions
from canopies_drake.safety_audit import SafetyAudit


def test_the_audit_matches_the_controller_cbf_values_at_random_poses():
    robot, controller = load_robot_config(), load_controller_config()
    kin = RobotKinematics(robot)
    home = home_positions(robot)
    hierarchy = build_hierarchy(
        load_hierarchy_config("figure4_safety"), robot, controller, kin.point_names, home[3:]
    )
    audit = SafetyAudit(robot, controller)
    walls = [i for i, n in enumerate(audit.names) if n.startswith("wall:")]
    pairs = [i for i, n in enumerate(audit.names) if n.startswith("pair:")]
    rng = np.random.default_rng(0)
    worst = np.inf
    for _ in range(50):
        q = home_positions(robot, (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-3, 3)))
        q[3:] += rng.uniform(-1.0, 1.0, 16)
        head = rng.uniform([-1.2, -0.9], [1.2, 0.7])
        hierarchy.barrier_values(kin.compute(q, head), TaskInputs())
        result = audit(q, head)
        np.testing.assert_allclose(result.margins[walls], hierarchy.last_rows["virtual_walls"].h)
        np.testing.assert_allclose(
            result.margins[pairs], hierarchy.last_rows["self_collisions"].h, atol=1e-9
        )
        worst = min(worst, result.worst)
        lo = np.array([j.position[0] for j in robot.joints])
        hi = np.array([j.position[1] for j in robot.joints])
        assert result.limit_excess == max(0.0, float(np.max(np.maximum(q[3:] - hi, lo - q[3:]))))
    assert worst < 0  # the draw included colliding poses: the comparison saw both signs
