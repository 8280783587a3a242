# The ir-sim peer world of shared/peers/README.md (irsim_world.yaml), in navrl's
# world format: 10 m x 10 m, walled; a 0.2 m diff-drive robot with a 180-beam lidar
# over 3.14 rad, range 7 m, noise 0.08 m; four wandering discs of radius 0.6 m at up
# to 0.2 m/s; three static shapes. The bench reads the scan every step and resets on
# collision, arrival or every 300 steps.
name: peer
bounds: [[0, 0], [10, 10]]
walls: true
control_period: 0.1
max_steps: 300
goal_tolerance: 0.3
robot: {radius: 0.2, v_min: 0.0, v_max: 1.0, w_max: 1.0}
lidar: {beams: 180, fov: 3.14, range_min: 0.0, range_max: 7.0, noise_std: 0.08}
start: [2, 2, 0]
goals: [[9, 9]]
statics:
  - {type: circle, center: [5, 2], radius: 0.8}
  # ir-sim rectangles are length x width with the heading given in `state`.
  - {type: box, center: [8, 5], size: [1.0, 1.2], angle: 1.0}
  - {type: box, center: [1, 8], size: [0.5, 2.1], angle: 1.3}
movers:
  - {shape: {type: disc, radius: 0.6}, start: [3.0, 6.5], speed: [0.0, 0.2], behaviours: [{type: wander, turn_std: 1.0}]}
  - {shape: {type: disc, radius: 0.6}, start: [6.5, 7.5], speed: [0.0, 0.2], behaviours: [{type: wander, turn_std: 1.0}]}
  - {shape: {type: disc, radius: 0.6}, start: [7.0, 2.5], speed: [0.0, 0.2], behaviours: [{type: wander, turn_std: 1.0}]}
  - {shape: {type: disc, radius: 0.6}, start: [3.5, 4.0], speed: [0.0, 0.2], behaviours: [{type: wander, turn_std: 1.0}]}
