# Figure 8: safety tasks over hand-guiding of both end effectors (Section 6.1.2, Eq. 30: 12 rows;
# an end effector nobody pushes is held still by its zero wrench).
levels:
  - name: joint_limits
    tasks: [{task: joint_limits}]
  # Not in the paper: a hand-guided tool's speed cap (ISO 10218-1), above the CBFs so that no
  # recovery from a breach moves a guided tool faster (canopies_drake/hqp/limits.py).
  - name: speed_limit
    tasks: [{task: tool_speed_limit}]
  - name: safety
    tasks: [{task: self_collisions}, {task: virtual_walls}]
  - name: operational
    tasks: [{task: hand_guiding, sides: [left, right]}]
