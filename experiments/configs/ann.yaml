# The thesis's comparison with ANN-based approaches (sections 2.7 and 4.6): Figs. 2.20-2.22,
# 4.15-4.18, Tables 4.1-4.3 (shoslif-sim reproduce ann).  Section 2.7's Set 1 and Set 2 (Set B)
# are chapter 2's sets (configs/chapter2.yaml); Set 3 (Set C) is the square route; chapter 4's
# Set 1, Set 2 and Set A come from eb3_loop with chapter 4's camera, randomisation, navigator
# and teaching (configs/chapter4.yaml; experiments/chapter4_sets.py).
experiment: ann
kind: artefacts
chapter: ann
description: SHOSLIF-N against an ALVINN-style MLP, a ROBIN-style RBF network and ELVIS
seeds: [0]
settings:
  networks:
    hidden: 4              # ALVINN: one hidden layer of 4 (to 9) tanh units
    outputs: 21            # Gaussian-coded heading units, 2 degrees apart
    rbf_centres: 60
    rbf_width_scale: 2.0
    elvis_components: 40
  restarts: 100            # section 2.7.1: 100 random initialisations ...
  epochs: 10000            # ... of 10,000 epochs each (5.2 CPU-days in the thesis)
  set1_per_class: 20       # section 2.7's Set 1: straight images of the five heading classes
  pcr_epochs_set_a: 1000   # Fig. 4.16: PCR initialisation, 1000 epochs
  pcr_epochs: 2000         # Figs. 4.17, 4.18
  state_classifier:        # Table 4.1: (I_t, s_{t-1}) -> s_t
    hidden: [[4, 4], [10, 6], [15, 10]]  # section 4.6.3: 4-15, then 4-10 units
    epochs: [100, 300, 1000]             # the most balanced on the two sets is kept
    restarts: 8
    rbf_centres: 60
  response_reps: 3000      # Table 4.2: timed acts per agent
  chapter4_sets:           # section 4.6: two occasions of the loop
    set1: {seed_offset: 2000, spacing_m: 0.85}  # Set 1: a continuous lap (the thesis: ~500)
    set_a_per_class: 20    # Set A: 100 straight views (Figs. 4.15, 4.16)
    teaching: {}           # Set 2: what chapter 4's teaching keeps (overrides: none)
    env: {}
  set3: {world: square_road, per_class: 20, rbf_centres: 20, seed_offset: 3000}
  complexity:              # Table 4.3
    n: [64, 128, 256, 512, 1024]
    base_shape: [30, 40]
    shapes: [[15, 20], [30, 40], [45, 60], [60, 80]]
    base_n: 256
    reps: 300
  quick:                   # the same protocol on the same loop, smaller
    restarts: 6
    epochs: 60
    set1_per_class: 10
    pcr_epochs_set_a: 100
    pcr_epochs: 100
    state_classifier: {hidden: [[4, 4], [10, 6]], epochs: [30, 100], restarts: 3}
    response_reps: 300
    chapter4_sets:
      set1: {spacing_m: 3.0}
      set_a_per_class: 10
      # the teacher's lap alone (no learner round), sparser fans, and the fish-eye made of
      # two yawed renders instead of the reference renderer
      teaching: {rounds: 0, fan: {every_m: 10.0, turn_every_m: 1.5}}
      env: {camera.fisheye_renders: null}
    set3: {per_class: 10, rbf_centres: 10}
    complexity: {n: [32, 64, 128], shapes: [[15, 20], [30, 40], [60, 80]], base_n: 64,
                 reps: 60}
