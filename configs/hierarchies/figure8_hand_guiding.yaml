# Figure 8: safety tasks over hand-guiding of both end effectors (Section 6.1.2, Eq. 30: 12 rows;
# an end effector nobody pushes is held still by its zero wrench).
levels:
  - name: joint_limits
    tasks: [{task: joint_limits}]
  - name: safety
    tasks: [{task: self_collisions}, {task: virtual_walls}]
  - name: operational
    tasks: [{task: hand_guiding, sides: [left, right]}]
