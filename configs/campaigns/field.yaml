# The field campaign: random pergola rows of three bunches, some behind leaves, harvested with
# the rendered cameras, over the spread of what a field robot meets: how often leaves hide a
# peduncle, how heavy, how low and how far along the cane the bunches hang, the wrist F/T
# sensors' bias and noise, the detector's noise and misses, and how late and how hard the
# operator who guides the tool to a hidden peduncle acts.
scenario: random_row_harvest
runs: 2000
seed: 2026
axes:
  # The row: positions along the cane, depths and masses drawn from this seed within the ranges.
  - {path: vineyard.random_bunches.seed, integers: [0, 999999]}
  - {path: vineyard.random_bunches.occluded_probability, uniform: [0.0, 0.6]}
  # Of the hidden peduncles, the share a leaf hides from the head only (the wrist camera's case).
  - {path: vineyard.random_bunches.head_only_probability, uniform: [0.0, 1.0]}
  # Heavier bunches (kg), hanging lower (m below the cane), spread further along it (m).
  - {path: "vineyard.random_bunches.mass_range[1]", uniform: [0.3, 1.0]}
  - {path: "vineyard.random_bunches.depth_range[1]", uniform: [0.12, 0.2]}
  - {path: "vineyard.random_bunches.x_range[1]", uniform: [0.5, 0.7]}
  # Wrist F/T sensors: a constant bias (N, then N·m) and white noise, from their own seed.
  - {path: "station.wrist_ft.bias[0]", uniform: [-1.0, 1.0]}
  - {path: "station.wrist_ft.bias[1]", uniform: [-1.0, 1.0]}
  - {path: "station.wrist_ft.bias[2]", uniform: [-1.0, 1.0]}
  - {path: "station.wrist_ft.bias[3]", uniform: [-0.05, 0.05]}
  - {path: "station.wrist_ft.bias[4]", uniform: [-0.05, 0.05]}
  - {path: "station.wrist_ft.bias[5]", uniform: [-0.05, 0.05]}
  - {path: station.wrist_ft.force_noise_std, log_uniform: [0.01, 0.3]}
  - {path: station.wrist_ft.torque_noise_std, log_uniform: [0.001, 0.03]}
  - {path: station.wrist_ft.seed, integers: [0, 999999]}
  # The detector: image and depth noise of each reported point, missed bunches, its own seed.
  - {path: perception_model.pixel_noise_std, uniform: [0.0, 2.0]}
  - {path: perception_model.depth_noise_std, uniform: [0.0, 0.01]}
  - {path: perception_model.miss_probability, uniform: [0.0, 0.2]}
  - {path: perception_model.seed, integers: [0, 999999]}
  # The operator: from the help request to the grab (s), and the largest guiding force (N).
  - {path: operator.reaction_delay, uniform: [0.5, 5.0]}
  - {path: operator.max_force, uniform: [8.0, 30.0]}
