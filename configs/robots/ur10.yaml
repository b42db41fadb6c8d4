# Universal Robots UR10 (CB3), standard DH as published by Universal Robots.
# Convention `dh` (docs/robot_models.md): link i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i); joint i turns
# about z of frame i-1. Frame 0 is the controller's base frame (as in ur5.yaml), frame 6 the tool flange
# (tool0), so no base / tool pose is needed. UR's "a" is Wikipedia's "r". Lengths [m], angles [rad].
# Limits: UR10 user manual (CB3) gives +-360 deg for every joint; the elbow is kept to +-180 deg as in
# ur5.yaml, because the upper arm physically blocks it beyond about +-pi.
format: fgcal-robot/1
name: ur10
source: >-
  Universal Robots, "DH Parameters for calculations of kinematics and dynamics" (support article 45257,
  universal-robots.com), table "UR10" (CB3): d1 = 0.1273, a2 = -0.612, a3 = -0.5723, d4 = 0.163941,
  d5 = 0.1157, d6 = 0.0922, alpha = [pi/2, 0, 0, pi/2, -pi/2, 0]; joint limits: UR10/CB3 user manual,
  technical specifications (+-360 deg), elbow restricted to +-180 deg.
# velocity [rad/s] / effort [Nm] (rated maxima, written into URDF <limit>): ros-industrial/universal_robot
# ur_description/config/ur10/joint_limits.yaml (UR10 CB3 user manual v3.13; UR article "Max. joint torques").
dh:
  - {name: shoulder_pan,  d: 0.1273,   theta: 0, a: 0.0,     alpha: 1.5707963267948966,  limits: [-6.283185307179586, 6.283185307179586], velocity: 2.0943951023931953, effort: 330.0}
  - {name: shoulder_lift, d: 0.0,      theta: 0, a: -0.612,  alpha: 0.0,                 limits: [-6.283185307179586, 6.283185307179586], velocity: 2.0943951023931953, effort: 330.0}
  - {name: elbow,         d: 0.0,      theta: 0, a: -0.5723, alpha: 0.0,                 limits: [-3.141592653589793, 3.141592653589793], velocity: 3.141592653589793, effort: 150.0}
  - {name: wrist_1,       d: 0.163941, theta: 0, a: 0.0,     alpha: 1.5707963267948966,  limits: [-6.283185307179586, 6.283185307179586], velocity: 3.141592653589793, effort: 56.0}
  - {name: wrist_2,       d: 0.1157,   theta: 0, a: 0.0,     alpha: -1.5707963267948966, limits: [-6.283185307179586, 6.283185307179586], velocity: 3.141592653589793, effort: 56.0}
  - {name: wrist_3,       d: 0.0922,   theta: 0, a: 0.0,     alpha: 0.0,                 limits: [-6.283185307179586, 6.283185307179586], velocity: 3.141592653589793, effort: 56.0}
# Mass model (gravity compliance, docs/error-models.md). Link i moves with joints 1..i; COM in link i's DH frame.
# Masses: ros-industrial/universal_robot, ur_description/config/ur10/physical_parameters.yaml (UR10 CB3).
# COMs: Universal Robots support article 45257 "DH Parameters for calculations of kinematics and dynamics",
# UR10e row (same link lengths as the CB3 within 1 mm; the CB3 row was not retrievable here); wrist 3 (0.2 kg)
# at its frame origin. A payload (tool + probe) is set per dataset.
mass_model:
  source: "masses: ur_description physical_parameters.yaml (UR10); COMs: UR article 45257, UR10e row"
  com_frame: dh
  links:
    - {mass: 7.778, com: [0.021, 0.0, 0.027]}
    - {mass: 12.93, com: [0.38, 0.0, 0.158]}
    - {mass: 3.87,  com: [0.24, 0.0, 0.068]}
    - {mass: 1.96,  com: [0.0, 0.007, 0.018]}
    - {mass: 1.96,  com: [0.0, 0.007, 0.018]}
    - {mass: 0.202, com: [0.0, 0.0, 0.0]}
  gravity: [0.0, 0.0, -9.80665]
