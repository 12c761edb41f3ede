# Figure 4: safety tasks over a lower-priority joint motion (Section 6.1.1). The sinusoidal
# motion is the posture task with a time-varying target.
levels:
  - name: joint_limits
    tasks: [{task: joint_limits}]
  - name: safety
    tasks: [{task: self_collisions}, {task: virtual_walls}]
  - name: operational
    tasks: [{task: posture}]
