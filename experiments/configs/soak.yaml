# Issue 21's soak: 30 consecutive laps of eb3_loop in one episode, with lighting randomisation
# and passers-by, by state-based SHOSLIF-N taught as chapter 4 teaches it (its navigator, its
# teaching, its camera: experiments/configs/chapter4.yaml).  Per lap: the outcome, the agent's
# retrievals per second of its own time, the worst correlation and the process's resident
# memory (drive_seeds.md: memory growth and the retrieval rate's ratio, second half of the laps
# over the first).  shoslif-sim run experiments/configs/soak.yaml; docs/experiments/any_floor.md.
experiment: soak
kind: closed_loop
description: 30 consecutive laps of eb3_loop, one episode; memory and retrieval rate per lap
seeds: [0]                   # the teaching seed
worlds: [eb3_loop]
agents:
  - name: shoslif-state
    params: {leaf_size: 32, k: 8, tolerance_deg: 8.0, state_weight: 40.0, global_taper: 1.0,
             turn_taper: null}
env:
  camera.fisheye: true       # the thesis's 3.6 mm fish-eye (appendix B)
  camera.fov_deg: 120.0
  camera.fisheye_renders: 1  # the reference renderer, as chapter 4
learn_env:
  randomize.lighting: true
  randomize.passers_by: true
conditions:
  randomised: {randomize.lighting: true, randomize.passers_by: true}
teaching:                    # chapter 4's
  rounds: 1
  fan: {every_m: 5.0, turn_every_m: 0.5, turn_offsets_deg: [10.0, -10.0],
        turn_shift_m: [0.2, -0.2]}
  intervention: {mode: safety}
  recover_every_m: 5.0
  transition_margin_m: 0.0
laps: 30
drive_seeds: [8]             # a drive seed that no other eb3_loop figure uses
supervised: false
outputs: {trajectories: true, gif_steps: 0}
