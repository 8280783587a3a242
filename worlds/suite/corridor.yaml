# Generalisation suite: a 36 m corridor, 1.6 m wide, between two small halls
# (maps/corridor.pgm, drawn by scripts/draw_suite_maps.py). Two people walk it,
# keeping to one side, so that passing them means keeping to the other.
name: corridor
control_period: 0.1
max_steps: 1200
start: [1.0, 1.5, 0.0]
goals: [[39.0, 1.5], [1.0, 1.5]]
statics:
  - {type: map, file: maps/corridor.yaml}
movers:
  - {shape: {type: disc, radius: 0.25}, start: [30.0, 1.8], speed: [0.3, 0.5], behaviours: [{type: patrol, waypoints: [[35.0, 1.8], [5.0, 1.8]]}], area: [[2.0, 0.75], [38.0, 2.25]]}
  - {shape: {type: disc, radius: 0.25}, start: [12.0, 1.8], speed: [0.3, 0.5], behaviours: [{type: patrol, waypoints: [[5.0, 1.8], [35.0, 1.8]]}], area: [[2.0, 0.75], [38.0, 2.25]]}
info: {suite: generalisation, kind: corridor}
