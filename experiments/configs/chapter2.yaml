# Thesis chapter 2 on the simulator's eb2_corner: Table 2.1, Figs. 2.10-2.16, Tables 2.2-2.4
# (shoslif-sim reproduce chapter2).  The sets are also the ANN comparison's Set 1 and Set 2.
experiment: chapter2
kind: artefacts
chapter: chapter2
description: the batch tree on chapter 2's learning set (section 2.6, Table 2.1)
seeds: [0]
settings:
  sets:                    # section 2.6.1 and Table 2.1: fan-protocol drives
    world: eb2_corner
    learn_laps: 4
    test_laps: 2           # another occasion: the test drives' seed is the seed + 1000
    spacing_m: 0.2         # a frame every so many metres at the turn
    learn_straight: 210    # in five heading classes (fans of five views)
    learn_corner: 108
    test_straight: 170     # Fig. 2.14's 204 test images
    test_corner: 34
  kcdb_k: 4                # Fig. 2.14: the MDF tree's k competitive paths
  tau: 0.05                # the MDF's variation criterion (2.5)
  retrieval_n: 2850        # Table 2.4
  retrieval_queries: 1000
  real_runs:               # section 2.6.6, Tables 2.2 and 2.3: three teaching drives
    drives: 3              # the learning collection's first drives
    straight: 280          # the thesis's 363 images: 280 straight, 83 at the corner
    corner: 83
    learn_repeats: 3       # Table 2.2: the least-disturbed of so many builds of each tree
    retrieval_reps: 2000   # Table 2.3: timed queries of each tree (median)
  examples: {straight: 4, corner: 2}   # Fig. 2.15's queries
  navigation:              # Fig. 2.16: an autonomous drive of the whole route
    agent: shoslif-mef     # the thesis's 30 successful drives were the MEF RPT's (2.6.6)
    params: {k: 1}         # the single path: the matching leaf's control signal
    laps: 5                # drives, each from the start of the route
    seed_offset: 1         # the drives' seed: the run's seed + this
  quick:
    sets: {learn_laps: 2, test_laps: 1, learn_straight: 105, learn_corner: 54,
           test_straight: 85, test_corner: 17}
    retrieval_n: 600
    retrieval_queries: 200
    real_runs: {drives: 2, straight: 185, corner: 55, learn_repeats: 1, retrieval_reps: 500}
    navigation: {laps: 1}
