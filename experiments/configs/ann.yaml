# The thesis's comparison with ANN-based approaches (sections 2.7 and 4.6): Figs. 2.20-2.22,
# 4.16-4.18, Tables 4.1 and 4.2 (shoslif-sim reproduce ann).  Set 1 and Set 2 of section 2.7
# are chapter 2's sets (configs/chapter2.yaml); chapter 4's sets are teacher laps of eb3_loop.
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
  set1_per_class: 20       # Set 1 / Set A: straight images of the five heading classes
  pcr_epochs_set_a: 1000   # Fig. 4.16: PCR initialisation, 1000 epochs
  pcr_epochs: 2000         # Figs. 4.17, 4.18, Table 4.2
  state_classifier:        # Table 4.1: (I_t, s_{t-1}) -> s_t
    hidden: [10, 6]
    restarts: 8
    epochs: 1000
    rbf_centres: 60
  response_reps: 3000      # Table 4.2: timed queries per model
  chapter4_sets:           # section 4.6: two teacher laps on different occasions
    world: eb3_loop
    set1: {seed_offset: 2000, spacing_m: 0.85}
    set2: {seed_offset: 3000, spacing_m: 1.4}
    stand_in: false        # true: chapter 2's sets stand in (the quick smoke test)
  quick:
    restarts: 6
    epochs: 60
    set1_per_class: 10
    pcr_epochs_set_a: 100
    pcr_epochs: 100
    state_classifier: {epochs: 50}
    response_reps: 300
    chapter4_sets: {stand_in: true}
