# The thesis's 3rd-floor test loop (Fig. 4.6): one L, one LZ, one RZ and three T junctions,
# corners 1-6 in driving order (counter-clockwise), corner 4 the RZ.  Corridor widths differ
# between segments and each segment has its own look, as in the Engineering Building.
schema: shoslif-sim/world-1
name: eb3_loop
description: >
  Third-floor loop of the thesis (Fig. 4.6), about 136 x 116 m of floor; the loop is driven
  counter-clockwise: T (1), L (2), LZ (3), RZ (4), T (5), T (6).
seed: 3
start: {x_m: 0.0, y_m: 0.0, yaw_deg: 0}
defaults: {width_m: 2.4, wall_height_m: 2.7, branch_length_m: 8.0}
appearance:
  wall: {color: [196, 192, 180], doors_per_10m: 1.0, posters_per_10m: 0.6}
  floor: {tile_m: 0.3, colors: [[152, 150, 142], [120, 118, 112]]}
  ceiling: {light_spacing_m: 4.0}
passers_by: {count: 8}
route:
  closed: true
  approach_m: 3.0
  exit_m: 1.0
  segments:
    - corridor: {length_m: 60.0, width_m: 2.4}
    - junction: {type: T, turn: L, branch: S, branch_length_m: 10.0,
                 appearance: {wall: {color: [205, 200, 160]}}}
    - corridor:
        length_m: 85.0
        width_m: 3.0
        appearance: {wall: {color: [210, 210, 206], doors_per_10m: 2.0, posters_per_10m: 0.3},
                     floor: {colors: [[160, 160, 156], [150, 150, 146]]}}
    - junction: {type: L}
    - corridor:
        length_m: 40.0
        width_m: 2.2
        appearance: {wall: {color: [182, 198, 176], notice_boards_per_10m: 0.8}}
    - junction: {type: LZ, offset_m: 6.0}
    - corridor:
        length_m: 25.0
        width_m: 2.6
        appearance: {wall: {color: [176, 190, 206], posters_per_10m: 1.5, doors_per_10m: 0.5}}
    - junction: {type: RZ, offset_m: 8.0}
    - corridor:
        length_m: 55.0
        width_m: 2.4
        appearance: {wall: {color: [214, 204, 178], notice_boards_per_10m: 0.6},
                     floor: {colors: [[140, 128, 112], [120, 110, 98]]}}
    - junction: {type: T, turn: L, branch: R}
    - corridor:
        length_m: auto
        width_m: 2.8
        appearance: {wall: {color: [168, 160, 150], doors_per_10m: 1.5},
                     floor: {style: carpet, colors: [[96, 100, 110], [86, 90, 100]]}}
    - junction: {type: T, turn: L, branch: S}
    - corridor:
        length_m: auto
        width_m: 2.4
        appearance: {wall: {color: [220, 216, 206], posters_per_10m: 1.0}}
