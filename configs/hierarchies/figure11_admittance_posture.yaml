# Figure 11: Figure 10 plus the preferred joint posture as the lowest level (Section 6.1.3).
levels:
  - name: joint_limits
    tasks: [{task: joint_limits}]
  - name: safety
    tasks: [{task: self_collisions}, {task: virtual_walls}]
  - name: operational
    tasks: [{task: admittance, sides: [left, right]}]
  - name: optimization
    tasks: [{task: posture}]
