# Simulator rig: four wide cameras around a van, one per side (front, left, right, back), 110 deg
# horizontal field of view, so each neighbour pair overlaps by about 20 deg. The shipped networks
# (checkpoints/stage1_ddad6_96x160.pt) were trained on the ddad6 rig only: this is the "rig the
# networks never saw" of docs/benchmarks.md. Positions span 3.6 m front to back.
name: ring4
reference: front
cameras:
  - {name: front, width: 160, height: 96, hfov_deg: 110.0, mount: {x: 2.10, y: 0.00, z: 1.70, pitch_deg: 4.0}}
  - {name: left,  width: 160, height: 96, hfov_deg: 110.0, mount: {x: 0.60, y: 1.00, z: 2.00, yaw_deg: 90.0, pitch_deg: 12.0, roll_deg: 1.0}}
  - {name: right, width: 160, height: 96, hfov_deg: 110.0, mount: {x: 0.60, y: -1.00, z: 2.00, yaw_deg: -91.0, pitch_deg: 11.0, roll_deg: -0.5}}
  - {name: back,  width: 160, height: 96, hfov_deg: 110.0, mount: {x: -1.50, y: 0.00, z: 1.90, yaw_deg: 180.0, pitch_deg: 8.0}}
