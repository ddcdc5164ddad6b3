# Chapter 2's test site (Figs. 2.9, 2.16): two straight corridors joined by one corner, used
# for training, then a corner and a corridor that the training drives never use.
schema: shoslif-sim/world-1
name: eb2_corner
description: >
  Second-floor corridors of chapter 2: corridor A, left corner, corridor B (trained), then a
  second left corner and corridor C that no training drive visits.
seed: 2
start: {x_m: 0.0, y_m: 0.0, yaw_deg: 0}
defaults: {width_m: 2.4, wall_height_m: 2.7}
appearance:
  wall: {color: [200, 196, 184], doors_per_10m: 1.2, posters_per_10m: 0.7}
passers_by: {count: 3}
route:
  closed: false
  approach_m: 3.0
  segments:
    - corridor: {length_m: 30.0, width_m: 2.2}
    - junction: {type: L}
    - corridor:
        length_m: 25.0
        width_m: 2.4
        appearance: {wall: {color: [190, 200, 186], notice_boards_per_10m: 0.6}}
    - junction: {type: L, train: false}
    - corridor:
        length_m: 20.0
        width_m: 2.4
        train: false
        appearance: {wall: {color: [206, 196, 176], doors_per_10m: 1.8}}
