# Issue 21's yardstick on the thesis's loop: state-based SHOSLIF-N taught with teach's
# defaults on eb3_loop, then 10 consecutive laps on each of drive seeds 1-7, against the
# stateless agent (shoslif-sim run experiments/configs/any_floor_eb3.yaml).  The other floors:
# any_floor.yaml.
experiment: any_floor_eb3
kind: closed_loop
description: shoslif-state with teach's defaults on eb3_loop, 10 laps on 7 drive seeds
seeds: [0]
worlds: [eb3_loop]
agents:
  - shoslif-state
  - name: shoslif-mdf
    params: {k: 4}
env:
  camera.fisheye: true
  camera.fov_deg: 120.0
learn_env:
  randomize.lighting: true
  randomize.passers_by: true
conditions:
  randomised: {randomize.lighting: true, randomize.passers_by: true}
data: {protocol: continuous, laps: 2, spacing_m: 0.2}
laps: 10
drive_seeds: [1, 2, 3, 4, 5, 6, 7]
supervised: false
outputs: {trajectories: true, gif_steps: 0, models: true}  # models: for replays
