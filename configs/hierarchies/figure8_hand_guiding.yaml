# Figure 8: safety tasks over hand-guiding of the right arm (Section 6.1.2).
levels:
  - name: joint_limits
    tasks: [{task: joint_limits}]
  - name: safety
    tasks: [{task: self_collisions}, {task: virtual_walls}]
  - name: operational
    tasks: [{task: hand_guiding, sides: [right]}]
