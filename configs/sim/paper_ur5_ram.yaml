# The paper's setup (Sec. 4): a UR5, the RAM target (rhombicuboctahedron with 13 ArUco markers) on the
# tool, one fixed 1280x720 webcam (the paper found 1280x720 best; distortion of the order of its Table 3),
# 70 calibration + 30 validation configurations (its real experiment), images rendered with blur, noise
# and uneven illumination. `fgcal simulate configs/sim/paper_ur5_ram.yaml --out DIR`.
format: fgcal-sim/1
name: ur5-ram-sim
seed: 0
setup: eye-to-hand
robot: ../robots/ur5.yaml                # nominal model (relative to this file)
actual_robot:                            # preset kinematic errors (paper eq. 46)
  sigma_omega: 0.003                     # [-] per component of δω (≈ rad of axis tilt)
  sigma_v_m: 0.0015                      # [m] per component of δv
camera:                                  # true intrinsics (Brown–Conrady, OpenCV order)
  width: 1280
  height: 720
  fx: 950.0
  fy: 950.0
  cx: 640.0
  cy: 360.0
  dist: [0.0497, -0.1873, 0.0005, -0.0003, -0.0026]
camera_placement:                        # the camera looks at the target at q_center
  distance_m: 1.0                        # from the target along the tool z axis ...
  up_m: 0.25                             # ... raised by this much [m]
target:
  type: rhombicuboctahedron              # rhombicuboctahedron | cube
  marker_length: 0.05                    # [m] black square of each marker
  edge_length: 0.06                      # [m] face edge (cube: cube side)
  dictionary: DICT_4X4_50
  build_error: {sigma_rad: 0.002, sigma_m: 0.0003}   # as-built markers vs. the nominal map
T_tool_target: {xyz: [0.0, 0.0, 0.08], quat_wxyz: [1.0, 0.0, 0.0, 0.0]}
configurations:
  q_center: [0.0, -1.2, 1.8, -0.6, 1.57, 0.0]        # [rad]
  q_spread: [0.5, 0.4, 0.4, 0.6, 0.6, 1.5]           # ± [rad], uniform
  n_calibration: 70
  n_validation: 30
  repeats: 1                             # frames per configuration (same pose_id)
  min_markers: 4                         # the paper's condition
joint_noise_rad: 1.0e-4                  # encoder noise of the readings
mode: images                             # images | corners (no rendering: projected corners + noise)
pixel_noise_px: 0.3                      # corners mode only
render:                                  # fgcal.sim.render.RenderSettings
  blur_sigma_px: 0.7
  noise_sigma: 1.5
  illumination: true
  # gamma: 2.2                           # camera response: files hold light^(1/gamma) (undeclared; 1: linear)
  # jpeg_quality: 90                     # JPEG-compress each image at this quality (0: lossless)
calibration_images: 20                   # rendered ChArUco views for the intrinsics (0: give the camera)
calibration_board: {squares_x: 7, squares_y: 5, square_length: 0.04, marker_length: 0.03, dictionary: DICT_5X5_100}
# unmodelled:                            # effects in the TRUTH only (truth.yaml records them); the dataset keeps
#                                        # the nominal model. Each key optional, a zero setting is no effect
#                                        # (docs/rendering.md "Unmodelled effects", fgcal.sim.effects)
#   compliance: {rad_per_nm: [0, 1.2e-5, 1.5e-5, 0, 0, 0], payload: {mass_kg: 0.5, com_m: [0, 0, 0.05]}}
#   joint_periodic: {amplitude_rad: [[1.0e-4, 3.0e-5], ...]}   # one row per joint, harmonics 1..K [rad];
#                                        # q_true = q_read + sum_k a_jk sin(k q_j + phi_jk); phase_rad: same
#                                        # shape, default drawn from the seed
#   joint_backlash_rad: 2.0e-4           # (or one per joint) true = reading +- half of it, per configuration
#   lens: {rational: [0.02, -0.05, 0.03], thin_prism: [8.0e-4, 0, -6.0e-4, 0]}   # k4 k5 k6, s1..s4; also
#                                        # tangential: [p1, p2], centre_offset_px: [dx, dy] (a decentred lens:
#                                        # distortion centre - principal point [px]), and declared: fit (dataset
#                                        # camera = best 5-coefficient fit) | nominal (the camera: block above)
#   print_scale: 1.005                   # the target printed 0.5 % too large (marker maps: each marker's side)
#   flatness: {shape: bend_x, amplitude_m: 5.0e-4}   # boards only; bend_x | bend_y | bump, > 0 towards the viewer
#   tool_pose_jitter: {sigma_m: 3.0e-4, sigma_rad: 3.0e-4}   # samples: tool_poses only; undeclared extra noise
