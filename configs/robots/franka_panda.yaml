# Franka Emika Panda (FER), 7 axes, modified DH (Craig) as published by Franka Emika.
# Convention `mdh` (docs/robot_models.md): link i = Rx(alpha_i) Tx(a_i) Rz(theta_i + q_i) Tz(d_i), where row i
# holds Craig's (alpha_{i-1}, a_{i-1}) -- the same layout as Franka's table, so the rows are copied as they
# stand; joint i turns about z of frame i. The table's last row ("Flange": a = 0, d = 0.107, alpha = 0) is
# not a joint: it is the `tool` pose below, so the tool frame is the flange frame F (not the hand / TCP).
# Lengths [m], angles [rad]. Note q = 0 itself is outside joint 4's range [-3.0718, -0.0698].
format: fgcal-robot/1
name: franka_panda
source: >-
  Franka Emika FCI documentation, "Robot and interface specifications" (frankaemika.github.io/docs/
  control_parameters.html): table "Denavit-Hartenberg parameters" (Craig's convention) for the kinematic
  chain, rows Joint 1-7 and Flange (d = 0.107 m, used as `tool`); joint limits q_min / q_max from the
  table "Limits for Panda" of the same page.
# velocity [rad/s] / effort [Nm] (rated maxima, written into URDF <limit>): the same FCI page, table "Limits for
# Panda" (q_dot max 2.1750 / 2.6100 rad/s, tau max 87 / 12 Nm).
mdh:
  - {name: panda_joint1, a: 0.0,     d: 0.333, alpha: 0.0,                 theta: 0, limits: [-2.8973, 2.8973], velocity: 2.175, effort: 87.0}
  - {name: panda_joint2, a: 0.0,     d: 0.0,   alpha: -1.5707963267948966, theta: 0, limits: [-1.7628, 1.7628], velocity: 2.175, effort: 87.0}
  - {name: panda_joint3, a: 0.0,     d: 0.316, alpha: 1.5707963267948966,  theta: 0, limits: [-2.8973, 2.8973], velocity: 2.175, effort: 87.0}
  - {name: panda_joint4, a: 0.0825,  d: 0.0,   alpha: 1.5707963267948966,  theta: 0, limits: [-3.0718, -0.0698], velocity: 2.175, effort: 87.0}
  - {name: panda_joint5, a: -0.0825, d: 0.384, alpha: -1.5707963267948966, theta: 0, limits: [-2.8973, 2.8973], velocity: 2.61, effort: 12.0}
  - {name: panda_joint6, a: 0.0,     d: 0.0,   alpha: 1.5707963267948966,  theta: 0, limits: [-0.0175, 3.7525], velocity: 2.61, effort: 12.0}
  - {name: panda_joint7, a: 0.088,   d: 0.0,   alpha: 1.5707963267948966,  theta: 0, limits: [-2.8973, 2.8973], velocity: 2.61, effort: 12.0}
tool: {xyz: [0.0, 0.0, 0.107], quat_wxyz: [1.0, 0.0, 0.0, 0.0]}
