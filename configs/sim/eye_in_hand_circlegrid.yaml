# Eye-in-hand: a 1280x720 camera on the UR5's flange looking along the tool z axis, a 10 x 10 modified circle
# grid (ROS-Industrial's: 25 mm spacing, 12.5 mm dots, one 25 mm origin dot) fixed in the cell, 0.55 m in front
# of the camera at q_center; the whole grid must be in view (findCirclesGrid finds all 100 dots or none).
# The renderer draws each dot as the exact perspective image of a circle; the truth is the projection of its
# centre, which the detector reaches by removing the perspective bias (docs/targets.md "Circle grids").
# `fgcal simulate THIS --out DIR`.
format: fgcal-sim/1
name: ur5-eye-in-hand-circlegrid-sim
seed: 0
setup: eye-in-hand
robot: ../robots/ur5.yaml
actual_robot: {sigma_omega: 0.003, sigma_v_m: 0.0015}
camera: {width: 1280, height: 720, fx: 950.0, fy: 950.0, cx: 640.0, cy: 360.0,
         dist: [0.0497, -0.1873, 0.0005, -0.0003, -0.0026]}
T_tool_cam: {xyz: [0.0, 0.06, 0.04], quat_wxyz: [1.0, 0.0, 0.0, 0.0]}   # camera on the flange [m]
target_placement: {distance_m: 0.55}     # the grid faces the camera at q_center, this far along its axis
target: {type: circle-grid, layout: modified, rows: 10, cols: 10, spacing: 0.025}
configurations:
  q_center: [0.0, -1.6, 1.6, -1.6, -1.57, 0.0]       # [rad] tool (and camera) looking down at the grid
  q_spread: [0.25, 0.2, 0.2, 0.25, 0.25, 1.2]        # ± [rad], uniform
  n_calibration: 70
  n_validation: 30
  repeats: 1
  min_markers: 100                       # features: all 100 dots in view
joint_noise_rad: 1.0e-4
mode: images
pixel_noise_px: 0.3
render: {blur_sigma_px: 0.7, noise_sigma: 1.5, illumination: true}
calibration_images: 0                    # the camera above is given to the solvers
