# Chapter 2's synthetic set 3 (Fig. 2.19): a white road on a dark floor, square trajectory.
schema: shoslif-sim/world-1
name: square_road
description: A 3 m wide white road painted on a dark floor, driven round a 20 m square.
seed: 1
surface: road
start: {x_m: 0.0, y_m: 0.0, yaw_deg: 0}
defaults: {width_m: 3.0}
appearance:
  floor: {style: road, road_color: [235, 235, 235], ground_color: [40, 40, 40]}
  ceiling: {style: none}
lighting: {ambient: 0.7, diffuse: 0.3, ceiling_lights: false}
route:
  closed: true
  segments:
    - corridor: {length_m: 17.0}
    - junction: {type: L}
    - corridor: {length_m: 17.0}
    - junction: {type: L}
    - corridor: {length_m: auto}
    - junction: {type: L}
    - corridor: {length_m: auto}
    - junction: {type: L}
