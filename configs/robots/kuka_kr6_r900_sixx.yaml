# KUKA KR 6 R900 sixx (KR AGILUS), standard DH built from KUKA's published dimensions and joint directions.
# KUKA publishes link dimensions, not a DH table; the table below places them in the standard DH convention
# `dh` (docs/robot_models.md): link i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), joint i about z of
# frame i-1, FK = base · L_1 ··· L_6 · tool. It is chosen so that q is the KUKA axis angle A1..A6 in radians
# (same zero, same positive direction as the KUKA controller): at q = 0 the upper arm and the forearm point
# horizontally along +x; in the base frame (ROS-Industrial's base_link: z up, x forward) A1 turns about -z,
# A2, A3 and A5 about +y, A4 and A6 about -x. `base: Rx(pi)` makes frame 0's z the A1 axis (-z), hence the
# negative d; theta_3 = -pi/2 turns the A3 -> A4 offset upwards; `tool: Rx(pi)` with theta_6 = pi makes the
# last frame ROS-Industrial's tool0 (z out of the flange, x down at q = 0).
# Dimensions [m]: base to the A2 axis height 0.400; A1 axis to A2 axis 0.025; A2 to A3 0.455; A3 to the A4
# line 0.035; A3 to the wrist centre along A4 0.420; wrist centre to the flange 0.080 (maximum reach of the
# wrist point 0.025 + 0.455 + sqrt(0.420^2 + 0.035^2) = 0.9015 m, the datasheet's 901.5 mm).
# velocity [rad/s] (rated maxima, written into URDF <limit>): the specification's axis speeds A1 360, A2 300,
# A3 360, A4 381, A5 388, A6 615 deg/s. No effort key: the specification gives no rated axis torques.
# The test suite (tests/test_robot_kuka.py) checks this table against the joint origins and axes of the
# ROS-Industrial description, written out independently, and against the datasheet's reach.
format: fgcal-robot/1
name: kuka_kr6_r900_sixx
source: >-
  KUKA Roboter GmbH, Specification KR AGILUS sixx (KR 6 R900 sixx): dimension drawing (400, 25, 455, 35, 420,
  80 mm), maximum reach 901.5 mm, table "Axis data" (A1 +-170 deg, A2 -190/+45 deg, A3 -120/+156 deg, A4 +-185
  deg, A5 +-120 deg, A6 +-350 deg; speeds 360, 300, 360, 381, 388, 615 deg/s); DH rows derived from them for this
  file (joint zeros and signs as KUKA's), cross-checked against the joint origins of ROS-Industrial
  kuka_experimental kuka_kr6_support/urdf/kr6r900sixx_macro.xacro (joint names joint_a1..joint_a6, tool0).
base: {xyz: [0.0, 0.0, 0.0], quat_wxyz: [0.0, 1.0, 0.0, 0.0]}
tool: {xyz: [0.0, 0.0, 0.0], quat_wxyz: [0.0, 1.0, 0.0, 0.0]}
dh:
  - {name: joint_a1, d: -0.400, theta: 0.0,                 a: 0.025, alpha: 1.5707963267948966,  limits: [-2.9670597283903604, 2.9670597283903604], velocity: 6.283185307179586}
  - {name: joint_a2, d: 0.0,    theta: 0.0,                 a: 0.455, alpha: 0.0,                 limits: [-3.3161255787892263, 0.7853981633974483], velocity: 5.235987755982989}
  - {name: joint_a3, d: 0.0,    theta: -1.5707963267948966, a: 0.035, alpha: 1.5707963267948966,  limits: [-2.0943951023931953, 2.722713633111154], velocity: 6.283185307179586}
  - {name: joint_a4, d: -0.420, theta: 0.0,                 a: 0.0,   alpha: -1.5707963267948966, limits: [-3.2288591161895095, 3.2288591161895095], velocity: 6.649704450098396}
  - {name: joint_a5, d: 0.0,    theta: 0.0,                 a: 0.0,   alpha: 1.5707963267948966,  limits: [-2.0943951023931953, 2.0943951023931953], velocity: 6.771877497737998}
  - {name: joint_a6, d: -0.080, theta: 3.141592653589793,   a: 0.0,   alpha: 0.0,                 limits: [-6.108652381980153, 6.108652381980153], velocity: 10.733774899765127}
