# A simple world for the robot path's end-to-end test (tests/robot_ros.rs): a walled
# 10 m x 6 m room at the robot's 20 Hz and 0.8 m/s, one pillar to go around, there
# and back. Not from the training generator.
name: robot-test
bounds: [[0, 0], [10, 6]]
walls: true
control_period: 0.05
max_steps: 800
goal_tolerance: 0.3
robot: {radius: 0.2, v_min: 0.0, v_max: 0.8}
start: [1.5, 3.0, 0.0]
goals: [[8.5, 3.4], [1.5, 2.6]]
statics:
  - {type: circle, center: [5.0, 3.0], radius: 0.5}
