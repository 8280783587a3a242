# Generalisation suite: an open 16 m x 12 m hall with four pillars and a crowd of
# ten moving people (wandering, crossing the robot's path, patrolling near it).
# All of them yield: they stop short of the robot.
name: crowd
bounds: [[0, 0], [16, 12]]
walls: true
control_period: 0.1
max_steps: 400
start: [1.5, 6.0, 0.0]
goals: [[14.5, 6.0], [8.0, 1.5], [8.0, 10.5], [14.5, 1.5], [1.5, 10.5], [1.5, 6.0]]
statics:
  - {type: circle, center: [5.0, 4.0], radius: 0.4}
  - {type: circle, center: [11.0, 4.0], radius: 0.4}
  - {type: circle, center: [5.0, 8.0], radius: 0.4}
  - {type: circle, center: [11.0, 8.0], radius: 0.4}
movers:
  - {shape: {type: disc, radius: 0.25}, start: [4.0, 2.0], speed: [0.3, 0.7], behaviours: [{type: wander, turn_std: 0.8}]}
  - {shape: {type: disc, radius: 0.25}, start: [12.0, 2.0], speed: [0.3, 0.7], behaviours: [{type: wander, turn_std: 0.8}]}
  - {shape: {type: disc, radius: 0.25}, start: [4.0, 10.0], speed: [0.3, 0.7], behaviours: [{type: wander, turn_std: 0.8}]}
  - {shape: {type: disc, radius: 0.25}, start: [12.0, 10.0], speed: [0.3, 0.7], behaviours: [{type: wander, turn_std: 0.8}]}
  - {shape: {type: disc, radius: 0.25}, start: [8.0, 6.0], speed: [0.3, 0.6], behaviours: [{type: cross, half_width: [1.5, 3.0]}]}
  - {shape: {type: disc, radius: 0.25}, start: [6.0, 6.0], speed: [0.3, 0.6], behaviours: [{type: cross, half_width: [1.5, 3.0]}]}
  - {shape: {type: disc, radius: 0.3}, start: [10.0, 6.0], speed: [0.2, 0.5], behaviours: [{type: cross, half_width: [1.0, 2.5]}]}
  - {shape: {type: disc, radius: 0.25}, start: [8.0, 3.0], speed: [0.3, 0.6], behaviours: [{type: patrol, count: 3}]}
  - {shape: {type: disc, radius: 0.25}, start: [8.0, 9.0], speed: [0.3, 0.6], behaviours: [{type: patrol, count: 3}]}
  - {shape: {type: box, size: [0.7, 0.45]}, start: [14.0, 9.0], speed: [0.3, 0.5], behaviours: [{type: zigzag, amplitude: 0.8, period: 3.0}]}
info: {suite: generalisation, kind: crowd}
