# Two-axis part positioner of ROS-Industrial's kinematic calibration example (real data, 2020), nominal
# standard DH as the source project defines it.
# The source applies each link as Trans_z(d) Rot_z(theta + q) Trans_x(r) Rot_x(alpha). Trans_z and Rot_z act
# along / about the same axis and commute, so this is fgcal's `dh` convention (docs/robot_models.md):
# link i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), with the source's r as a; joint i turns about z of
# frame i-1. Frame 0 is the positioner's DH frame 0 (on joint 1's axis), frame 2 the target mount (tool).
# The source also puts the chain into its cell with a fixed base offset (Trans(2.2, 0, 1.6) Rot_x(pi/2));
# that is a cell placement, not part of the positioner, so it is not here: fgcal.io.importers.ical_positioner
# folds it into the dataset's initial T_tracker_base (docs/positioner.md). Lengths [m], angles [rad].
format: fgcal-robot/1
name: ical_positioner_2axis
source: >-
  ros-industrial/industrial_calibration (Apache-2.0), examples/kinematic_calibration.cpp,
  createTwoAxisPositioner(): DH rows [d, theta, r, alpha] j1 = [0, 0, 0, -pi/2], limits [-pi, pi];
  j2 = [-0.475, -pi/2, 0, 0], limits [-2pi, 2pi]; DHTransform::createRelativeTransform (core/dh_chain.h)
  applies Trans_z(d) Rot_z(theta + q) Trans_x(r) Rot_x(alpha). No velocity, effort or mass data are given.
dh:
  - {name: j1, d: 0.0,    theta: 0.0,                 a: 0.0, alpha: -1.5707963267948966, limits: [-3.141592653589793, 3.141592653589793]}
  - {name: j2, d: -0.475, theta: -1.5707963267948966, a: 0.0, alpha: 0.0,                 limits: [-6.283185307179586, 6.283185307179586]}
