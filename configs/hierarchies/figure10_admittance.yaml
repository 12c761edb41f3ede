# Figure 10: safety tasks over the admittance of both end effectors (Section 6.1.3).
levels:
  - name: joint_limits
    tasks: [{task: joint_limits}]
  - name: safety
    tasks: [{task: self_collisions}, {task: virtual_walls}]
  - name: operational
    tasks: [{task: admittance, sides: [left, right]}]
