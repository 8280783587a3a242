# Generalisation suite: an office of eight rooms off a 2 m corridor, every room
# entered through a 0.9 m door (maps/office.pgm, drawn by scripts/draw_suite_maps.py,
# not by the training generator). Two people walk the corridor, one wanders a room.
name: office
control_period: 0.1
max_steps: 500
start: [3.5, 3.5, 0.0]
goals: [[7.5, 11.5], [17.5, 4.0], [2.0, 11.0], [12.5, 2.0], [16.5, 12.5], [1.0, 7.0], [6.5, 4.5]]
statics:
  - {type: map, file: maps/office.yaml}
movers:
  - {shape: {type: disc, radius: 0.25}, start: [5.0, 7.2], speed: [0.3, 0.6], behaviours: [{type: patrol, waypoints: [[1.0, 7.3], [19.0, 7.3]]}], area: [[0.2, 6.2], [19.8, 7.8]]}
  - {shape: {type: disc, radius: 0.25}, start: [15.0, 6.7], speed: [0.3, 0.6], behaviours: [{type: patrol, waypoints: [[19.0, 6.7], [1.0, 6.7]]}], area: [[0.2, 6.2], [19.8, 7.8]]}
  - {shape: {type: disc, radius: 0.25}, start: [12.5, 11.0], speed: [0.2, 0.4], behaviours: [{type: wander, turn_std: 0.8}], area: [[10.2, 8.2], [14.8, 13.8]]}
info: {suite: generalisation, kind: office}
