# Issue 21's yardstick: state-based SHOSLIF-N taught with teach's defaults (no setting beyond
# the world and the agent) on floors it was never tuned for, against the stateless agent
# trained on two teacher laps (shoslif-sim run experiments/configs/any_floor.yaml).  The
# validation worlds and seeds are fixed here so that the figure can be rerun; the claim must
# also hold on loops that are not listed (other random:SEED).  Generated loops chosen for
# right turns, T junctions whose straight branch the route leaves, and Z junctions:
#   random:21   L LZ RZ L L R L T(turn R, branch S) T(L, S) L            184 m
#   random:135  T(L, R) LZ RZ T(L, S) L T(S, R) T(R, L) X L T(L, R)      183 m
#   random:54   L X L T(S, R) T(R, L) X T(L, S) T(L, S) LZ RZ L          199 m
#   random:98   L RZ LZ L T(L, R) R T(R, S) L L RZ LZ T(L, S)            217 m
#   random:109  T(L, S) LZ RZ L T(S, R) T(L, R) L R T(R, S) T(L, S) T(L, R)  229 m
#   random:16   T(L, S) LZ RZ L X R L X L T(S, R) T(L, R)                248 m
# (eb3_loop's 10-lap drives on drive seeds 1-7: any_floor_eb3.yaml.)
experiment: any_floor
kind: closed_loop
description: shoslif-state with teach's defaults on shipped and generated loops, 5 drive seeds
seeds: [0, 1, 2]             # the teaching seeds (and the stateless agent's collections):
                             # one teaching seed cannot rank teaching procedures (any_floor.md)
worlds: [square_road, "random:21", "random:135", "random:54", "random:98", "random:109",
         "random:16"]
agents:
  - shoslif-state            # its defaults, taught with teach's defaults
  - name: shoslif-mdf        # the stateless comparison, trained on two teacher laps
    params: {k: 4}
env:                         # the robot's camera: the thesis's 3.6 mm fish-eye (appendix B)
  camera.fisheye: true
  camera.fov_deg: 120.0
learn_env:                   # teaching under the day's variations
  randomize.lighting: true
  randomize.passers_by: true
conditions:
  randomised: {randomize.lighting: true, randomize.passers_by: true}
data: {protocol: continuous, laps: 2, spacing_m: 0.2}
laps: 5
drive_seeds: [6, 7, 8, 9, 10]  # apart from what teaching draws (teach.learning_draws)
supervised: false
outputs: {trajectories: true, gif_steps: 0, models: true}  # models: for replays
