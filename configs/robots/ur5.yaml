# UR5 with the nominal twists of the paper's Table 1 (Balanji, Turgut, Tunc), in its base frame.
# Table 1 lists each twist as [ω; v] with v = -ω × p for a point p on the joint axis (our order).
# Home pose T_st(0): the orientation of UR's tool0 at q = 0 in this base frame (standard UR5 DH,
# d6 = 0.0823 m along the last axis), placed on the axis of ξ6 as Table 1 gives it (z = -0.00445 m;
# the UR5 DH value d1 - d5 would be -0.00549 m — Table 1's number is kept).
format: fgcal-robot/1
name: ur5
source: "nominal twists: Balanji et al., Table 1; home orientation: UR5 DH (Universal Robots), tool on the axis of xi6"
# velocity [rad/s] / effort [Nm] (rated maxima, written into URDF <limit>): ros-industrial/universal_robot
# ur_description/config/ur5/joint_limits.yaml (UR5 CB3 user manual v3.13; UR article "Max. joint torques").
joints:
  - {name: shoulder_pan,  type: revolute, twist: [0, 0, 1, 0, 0, 0],               limits: [-6.2832, 6.2832], velocity: 3.141592653589793, effort: 150.0}
  - {name: shoulder_lift, type: revolute, twist: [0, -1, 0, 0.089159, 0, 0],       limits: [-6.2832, 6.2832], velocity: 3.141592653589793, effort: 150.0}
  - {name: elbow,         type: revolute, twist: [0, -1, 0, 0.089159, 0, 0.425],   limits: [-3.1416, 3.1416], velocity: 3.141592653589793, effort: 150.0}
  - {name: wrist_1,       type: revolute, twist: [0, -1, 0, 0.089159, 0, 0.81725], limits: [-6.2832, 6.2832], velocity: 3.141592653589793, effort: 28.0}
  - {name: wrist_2,       type: revolute, twist: [0, 0, -1, 0.10915, -0.81725, 0], limits: [-6.2832, 6.2832], velocity: 3.141592653589793, effort: 28.0}
  - {name: wrist_3,       type: revolute, twist: [0, -1, 0, -0.00445, 0, 0.81725], limits: [-6.2832, 6.2832], velocity: 3.141592653589793, effort: 28.0}
home:
  xyz: [-0.81725, -0.19145, -0.00445]
  quat_wxyz: [0.7071067811865476, 0.7071067811865476, 0.0, 0.0]
# Mass model (gravity compliance, docs/error-models.md). Link i moves with joints 1..i; COM in the base frame at
# q = 0 (this file has no DH frames). Masses: ros-industrial/universal_robot ur_description/config/ur5/
# physical_parameters.yaml (UR5 CB3). COMs: UR support article 45257, UR5e row (DH frames), mapped to this base
# frame through the UR5 DH table (d1 0.089159, a2 -0.425, a3 -0.39225, d4 0.10915, d5 0.09465, d6 0.0823),
# whose base frame is the one of the twists above.
mass_model:
  source: "masses: ur_description physical_parameters.yaml (UR5); COMs: UR article 45257, UR5e row, in the base frame"
  com_frame: base
  links:
    - {mass: 3.7,    com: [0.0, -0.00193, 0.063549]}
    - {mass: 8.393,  com: [-0.2125, -0.11336, 0.089159]}
    - {mass: 2.275,  com: [-0.66725, -0.0265, 0.089159]}
    - {mass: 1.219,  com: [-0.81725, -0.10735, 0.072819]}
    - {mass: 1.219,  com: [-0.81725, -0.12549, -0.003691]}
    - {mass: 0.1879, com: [-0.81725, -0.190291, -0.005491]}
  gravity: [0.0, 0.0, -9.80665]
