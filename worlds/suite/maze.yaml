# Generalisation suite: a 7 x 7 maze of 2 m cells (maps/maze.pgm, drawn by
# scripts/draw_suite_maps.py). Static only; the legs cross it corner to corner.
name: maze
control_period: 0.1
max_steps: 900
start: [1.0, 1.0, 0.0]
goals: [[13.0, 13.0], [1.0, 13.0], [13.0, 1.0], [7.0, 7.0], [1.0, 1.0]]
statics:
  - {type: map, file: maps/maze.yaml}
info: {suite: generalisation, kind: maze}
