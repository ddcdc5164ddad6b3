# make demo: a small closed-loop comparison on the chapter-2 corner, about 5 minutes.
experiment: demo
kind: closed_loop
description: state-based SHOSLIF-N and the baselines on eb2_corner, one seed
seeds: [0]
worlds: [eb2_corner]
agents:
  - name: shoslif-state
    params: {leaf_size: 32, k: 8, tolerance_deg: 8.0, state_weight: 40.0, global_taper: 1.0,
             turn_taper: null}
  - name: shoslif-mdf
    params: {k: 4}
  - name: alvinn
  - name: robin
  - name: elvis
env: {camera.fisheye: true, camera.fov_deg: 120.0}
conditions:
  plain: {}
teaching:
  rounds: 1
  fan: {every_m: 5.0, turn_every_m: 0.5, turn_offsets_deg: [10.0, -10.0], turn_shift_m: [0.2, -0.2]}
  intervention: {mode: safety}
  recover_every_m: 5.0
  transition_margin_m: 0.0
data: {protocol: continuous, laps: 2, spacing_m: 0.2}
laps: 1
supervised: true
outputs: {trajectories: true, gif_steps: 36}
