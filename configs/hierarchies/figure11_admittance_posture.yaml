# Figure 11: Figure 10 plus the preferred joint posture as the lowest level (Section 6.1.3).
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
    tasks: [{task: admittance, sides: [left, right]}]
  - name: optimization
    tasks: [{task: posture}]
