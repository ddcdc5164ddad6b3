# Memory loss (the thesis's "flexibility problem", section 4.6 and Table 4.3): learn the
# chapter-2 corner (A), then a generated loop (B); how much of A each agent keeps.
experiment: memory_loss
kind: memory_loss
description: learn eb2_corner, then random:25; heading error on held-out laps of both
seeds: [0, 1, 2]
world_a: eb2_corner
world_b: "random:25"
agents:
  - name: shoslif-incremental          # taught on A, then taught on B
    params: {k: 4, tolerance_deg: 3.0}
  - name: alvinn                       # trained on A, then back-propagation on B alone
  - name: robin                        # B's centres added, weights re-fitted on B
    label: robin-grow
    params: {grow_centres: 30}
  - name: robin                        # weights re-fitted over every sample seen
    label: robin-rls
  - name: shoslif-mdf                  # the batch tree, rebuilt over A and B
    params: {k: 4}
env: {camera.fisheye: true, camera.fov_deg: 120.0}
data: {protocol: continuous, laps: 2, spacing_m: 0.3}
teaching:                              # the teacher's lap, plain: no fans, no recovery
  rounds: 0
  fan: {every_m: null, turn_every_m: null}
  intervention: {mode: gap}
  recover_every_m: null
  transition_margin_m: 0.0
