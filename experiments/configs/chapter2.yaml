# Thesis chapter 2 on the simulator's eb2_corner: Table 2.1, Figs. 2.10-2.14, Table 2.4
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
  quick:
    sets: {learn_laps: 2, test_laps: 1, learn_straight: 105, learn_corner: 54,
           test_straight: 85, test_corner: 17}
    retrieval_n: 600
    retrieval_queries: 200
