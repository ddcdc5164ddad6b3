# The closed-loop benchmark: every agent on every world, over seeds, with lighting and
# passers-by off and on (shoslif-sim run experiments/configs/closed_loop.yaml).  Each agent
# learns once per world and seed (taught on line, or trained on two teacher laps), then drives.
experiment: closed_loop
kind: closed_loop
description: all agents x worlds x seeds, randomisation off and on
seeds: [0, 1, 2]
worlds: [eb2_corner, "random:3", eb3_loop, square_road]   # random:3: right turns, X junctions
agents:
  - name: shoslif-state                      # chapter 4's navigator and teaching
    params: {leaf_size: 32, k: 8, tolerance_deg: 8.0, state_weight: 40.0, global_taper: 1.0,
             turn_taper: null}
  - name: shoslif-incremental                # chapter 3: taught on line, one learner round
    params: {k: 4, tolerance_deg: 3.0}
    teaching: {intervention.mode: gap, recover_every_m: null}
  - name: shoslif-mdf
    params: {k: 4}
  - name: shoslif-mef
    params: {k: 4}
  - name: alvinn
  - name: robin
  - name: elvis
env:                                         # the thesis's fish-eye camera, for every agent
  camera.fisheye: true
  camera.fov_deg: 120.0
learn_env:                                   # learning under the day's variations
  randomize.lighting: true
  randomize.passers_by: true
conditions:
  plain: {}
  randomised: {randomize.lighting: true, randomize.passers_by: true}
teaching:
  rounds: 1
  fan: {every_m: 5.0, turn_every_m: 0.5, turn_offsets_deg: [10.0, -10.0], turn_shift_m: [0.2, -0.2]}
  intervention: {mode: safety}
  recover_every_m: 5.0
  transition_margin_m: 0.0
data:
  protocol: continuous
  laps: 2
  spacing_m: 0.5
laps: 1
supervised: true
outputs:
  trajectories: true
  gif_steps: 48
