# Thesis chapter 3, on-line incremental learning: Fig. 3.4, Table 3.1, Figs. 3.5 and 3.8
# (shoslif-sim reproduce chapter3).
experiment: chapter3
kind: artefacts
chapter: chapter3
description: the incremental tree of a teaching drive, its retrieval, its learning time
seeds: [0]
settings:
  world: eb2_corner
  accepted: 180          # Table 3.1: the tree after this many accepted images (the thesis's)
  tolerance_deg: 3.0     # a frame is rejected when its retrieved heading is this close
  P1: 50                 # samples that fix a macro node
  P2: 10                 # samples that make a micro node grow children
  max_laps: 6            # the teaching drive's laps at most
  test_straight: 195     # Fig. 3.5's test set (the thesis's 328 images)
  test_corner: 133
  competitive_paths: 4
  timing_record:         # Fig. 3.4: the teaching drive's frames, learned by each ILA
    accepted: 182        # the thesis's first 182 accepted images
    P1: 50
    P2: 10
    repeats: 3           # per image, the least-disturbed of so many replays
  timing:                # Fig. 3.8: every sample accepted
    n: 400
    P1: 150
    P2: 30
    n_large: 10000
    repeats: 3
  quick:
    accepted: 90
    test_straight: 97
    test_corner: 66
    timing_record: {accepted: 90, repeats: 1}
    timing: {n: 200, P1: 75, P2: 15, n_large: 1000, repeats: 1}
