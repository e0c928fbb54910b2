# Simulator rig: a KITTI-like stereo pair as mounted on car "a" of a fleet (per-sequence residual benchmark,
# docs/benchmarks.md). Car b's right camera sits 5 cm further out and is turned 1 deg in yaw.
cameras:
  - {name: left, width: 192, height: 64, hfov_deg: 82.0, mount: {x: 0.27, y: 0.27, z: 1.65}}
  - {name: right, width: 192, height: 64, hfov_deg: 82.0, mount: {x: 0.27, y: -0.27, z: 1.65, yaw_deg: 0.0}}
