# Thesis chapter 4 and appendix B: state-based SHOSLIF-N on the third-floor loop, against the
# stateless agent trained on the same teacher frames (shoslif-sim reproduce chapter4, or
# shoslif-sim run experiments/configs/chapter4.yaml).  What each setting does and what else
# was measured: docs/experiments/chapter4.md.
experiment: chapter4
kind: artefacts
chapter: chapter4
description: state-based SHOSLIF-N taught on eb3_loop drives consecutive laps
seeds: [0]
settings:
  world: eb3_loop
  laps: 10             # consecutive laps of the state-based agent
  stateless_laps: 3
  network_laps: 3      # consecutive laps of each network of section 4.6 (networks, below)
  # the thesis's camera had a 3.6 mm fish-eye lens (appendix B); with the default 60-degree
  # pinhole the left turns and the LZ look alike in the attention windows
  env:
    camera.fisheye: true
    camera.fov_deg: 120.0
    # the reference renderer (one wide render): with the default yawed renders (images within
    # a few grey levels) the taught model drove 9, 10 and 7 of 10 laps on drive seeds 1-3;
    # docs/experiments/chapter4.md
    camera.fisheye_renders: 1
    randomize.lighting: true
    randomize.passers_by: true
  agent:               # shoslif-state; global_taper: the global view tapered to its edges
    leaf_size: 32
    k: 8
    tolerance_deg: 8.0
    state_weight: 40.0
    global_taper: 1.0
    turn_taper: null   # the turns tapered too, as the straights
  stateless:           # shoslif-mdf
    k: 4
  # section 4.6.3: the MLP (ALVINN) and the RBF network (ROBIN), trained on the frames of the
  # same teacher drive as the stateless agent, with their defaults (as the closed-loop
  # benchmark trains them)
  networks:
    alvinn:
      hidden: 4        # tanh hidden units (ALVINN's 4)
      epochs: 2000     # trainbpx epochs from the PCR initialisation
    robin:
      n_centres: 60    # centres chosen by orthogonal least squares
  teaching:
    rounds: 1          # the teacher's lap, then one lap driven by the learner
    fan:
      every_m: 5.0     # straight fans at the default offsets, +-5 and +-10 deg
      turn_every_m: 0.5
      turn_offsets_deg: [10.0, -10.0]
      turn_shift_m: [0.2, -0.2]   # 0.2 m left and right of the centre line, turned further out
    intervention:
      mode: safety     # the teacher takes the joystick when the robot strays
    recover_every_m: 5.0
    transition_margin_m: 0.0   # section 4.5's rule
  quick:               # --quick: the same loop and states, smaller: one lap each, the
    # teacher's lap alone (no learner round), sparser fans, and the fish-eye made of two
    # yawed renders instead of the reference renderer (as the ann chapter's quick sets)
    laps: 1
    stateless_laps: 1
    network_laps: 1
    teaching: {rounds: 0, fan: {every_m: 10.0, turn_every_m: 1.5}}
    env: {camera.fisheye_renders: null}
