# The first 2 s of four seeded random rows, scripted perception: the campaign machinery end to
# end (tests/campaign/ runs it on 1 and 2 workers, locally and on Ray), not a harvest study.
# The runs stop before any bunch is harvested, so none passes and each keeps its run folder.
scenario: random_row_harvest
runs: 4
seed: 7
overrides: [perception=scripted, duration=2.0]
axes:
  - {path: vineyard.random_bunches.seed, integers: [0, 1000]}
  - {path: station.wrist_ft.force_noise_std, uniform: [0.0, 0.2]}
