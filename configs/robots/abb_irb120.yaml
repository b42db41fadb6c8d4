# ABB IRB 120-3/0.6, standard DH built from ABB's published dimensions and joint directions.
# ABB publishes link dimensions, not a DH table; the table below places them in the standard DH convention
# `dh` (docs/robot_models.md): link i = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), joint i about z of
# frame i-1. It is chosen so that q is ABB's axis angle (same zero and same positive direction):
# at q = 0 the upper arm is vertical and the forearm horizontal along +x; axis 1 turns about +z, axes 2, 3, 5
# about +y, axes 4, 6 about +x of the base frame. The theta offsets (-pi/2 on axis 2, pi on axis 6) make
# frame 6 the ROS-Industrial `tool0` frame (z out of the flange, along +x at q = 0).
# Dimensions [m]: base to axis 2: 0.290; axis 2 to axis 3: 0.270; axis 3 to the axis-4 line: 0.070;
# axis 3 to the wrist centre along axis 4: 0.302; wrist centre to flange: 0.072.
# The test suite checks this table against tests/data/abb_irb120_dims.urdf, written from the same drawing.
format: fgcal-robot/1
name: abb_irb120
source: >-
  ABB, Product specification IRB 120 (3HAC035960-001): dimension drawing of the IRB 120-3/0.6
  (290, 270, 70, 302, 72 mm) and table "Working range" (axis 1 +-165 deg, axis 2 +-110 deg,
  axis 3 +70/-110 deg, axis 4 +-160 deg, axis 5 +-120 deg, axis 6 +-400 deg); DH rows derived from
  them for this file (joint zeros and signs as ABB's), cross-checked against the joint origins of the
  ROS-Industrial abb_irb120_support description.
# velocity [rad/s] (rated maxima, written into URDF <limit>): the product specification's "Axis max speed"
# (250, 250, 250, 320, 320, 420 deg/s, as ROS-Industrial's abb_irb120_support has them). ABB publishes no joint
# torques, so there is no effort key (URDF exports write effort="0", ROS-Industrial's "unknown").
dh:
  - {name: axis_1, d: 0.290, theta: 0.0,                 a: 0.0,   alpha: -1.5707963267948966, limits: [-2.8797932657906435, 2.8797932657906435], velocity: 4.363323129985824}
  - {name: axis_2, d: 0.0,   theta: -1.5707963267948966, a: 0.270, alpha: 0.0,                 limits: [-1.9198621771937625, 1.9198621771937625], velocity: 4.363323129985824}
  - {name: axis_3, d: 0.0,   theta: 0.0,                 a: 0.070, alpha: -1.5707963267948966, limits: [-1.9198621771937625, 1.2217304763960306], velocity: 4.363323129985824}
  - {name: axis_4, d: 0.302, theta: 0.0,                 a: 0.0,   alpha: 1.5707963267948966,  limits: [-2.792526803190927, 2.792526803190927], velocity: 5.585053606381854}
  - {name: axis_5, d: 0.0,   theta: 0.0,                 a: 0.0,   alpha: -1.5707963267948966, limits: [-2.0943951023931953, 2.0943951023931953], velocity: 5.585053606381854}
  - {name: axis_6, d: 0.072, theta: 3.141592653589793,   a: 0.0,   alpha: 0.0,                 limits: [-6.981317007977318, 6.981317007977318], velocity: 7.3303828583761845}
