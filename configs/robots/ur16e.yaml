# Universal Robots UR16e (e-Series), standard DH as published by Universal Robots.
# Convention `dh` (docs/robot_models.md): link i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i); joint i turns
# about z of frame i-1. Frame 0 is the controller's base frame, frame 6 the tool flange (tool0).
# Lengths [m], angles [rad].
# Limits: UR16e user manual (e-Series) gives +-360 deg for every joint; the elbow is kept to +-180 deg
# (the upper arm physically blocks it beyond about +-pi), as in ur5.yaml.
format: fgcal-robot/1
name: ur16e
source: >-
  Universal Robots, "DH Parameters for calculations of kinematics and dynamics" (support article 45257,
  universal-robots.com), table "UR16e": d1 = 0.1807, a2 = -0.4784, a3 = -0.36, d4 = 0.17415, d5 = 0.11985,
  d6 = 0.11655, alpha = [pi/2, 0, 0, pi/2, -pi/2, 0]; joint limits: UR16e user manual (e-Series),
  technical specifications (+-360 deg), elbow restricted to +-180 deg.
# velocity [rad/s] / effort [Nm] (rated maxima, written into URDF <limit>): ros-industrial/universal_robot
# ur_description/config/ur16e/joint_limits.yaml (UR16e user manual v5.8; UR article "Max. joint torques").
dh:
  - {name: shoulder_pan,  d: 0.1807,  theta: 0, a: 0.0,     alpha: 1.5707963267948966,  limits: [-6.283185307179586, 6.283185307179586], velocity: 2.0943951023931953, effort: 330.0}
  - {name: shoulder_lift, d: 0.0,     theta: 0, a: -0.4784, alpha: 0.0,                 limits: [-6.283185307179586, 6.283185307179586], velocity: 2.0943951023931953, effort: 330.0}
  - {name: elbow,         d: 0.0,     theta: 0, a: -0.36,   alpha: 0.0,                 limits: [-3.141592653589793, 3.141592653589793], velocity: 3.141592653589793, effort: 150.0}
  - {name: wrist_1,       d: 0.17415, theta: 0, a: 0.0,     alpha: 1.5707963267948966,  limits: [-6.283185307179586, 6.283185307179586], velocity: 3.141592653589793, effort: 56.0}
  - {name: wrist_2,       d: 0.11985, theta: 0, a: 0.0,     alpha: -1.5707963267948966, limits: [-6.283185307179586, 6.283185307179586], velocity: 3.141592653589793, effort: 56.0}
  - {name: wrist_3,       d: 0.11655, theta: 0, a: 0.0,     alpha: 0.0,                 limits: [-6.283185307179586, 6.283185307179586], velocity: 3.141592653589793, effort: 56.0}
# Mass model (gravity compliance, docs/error-models.md). Link i moves with joints 1..i; COM in link i's DH frame.
# Universal Robots support article 45257 ("DH Parameters for calculations of kinematics and dynamics"), UR16e
# row, as transcribed in UniversalRobots/Universal_Robots_ROS2_Description config/ur16e/physical_parameters.yaml
# (its comments give the article's "model" COM per link).
mass_model:
  source: "UR article 45257, UR16e row (via Universal_Robots_ROS2_Description physical_parameters.yaml)"
  com_frame: dh
  links:
    - {mass: 7.369, com: [0.0, -0.016, 0.030]}
    - {mass: 10.45, com: [0.302, 0.0, 0.160]}
    - {mass: 4.321, com: [0.194, 0.0, 0.065]}
    - {mass: 2.18,  com: [0.0, -0.009, 0.011]}
    - {mass: 2.033, com: [0.0, 0.018, 0.012]}
    - {mass: 0.907, com: [0.0, 0.0, -0.044]}
  gravity: [0.0, 0.0, -9.80665]
