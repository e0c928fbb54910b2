# Simulator rig: a KITTI-like forward rig of four cameras (two grey, two colour), every one facing the
# direction of travel: the grey pair 0.54 m apart, each colour camera 0.06 m left of its grey one.
# Baselines 0.06-0.54 m, all four overlapping nearly everywhere: the layout of the real forward rig of
# issue 13, where the translation error lay along the optical axis.
name: forward4
reference: cam0
cameras:
  - {name: cam0, width: 192, height: 64, hfov_deg: 82.0, mount: {x: 0.27, y: 0.27, z: 1.65}}
  - {name: cam1, width: 192, height: 64, hfov_deg: 82.0, mount: {x: 0.27, y: -0.27, z: 1.65, yaw_deg: 0.3, pitch_deg: -0.2}}
  - {name: cam2, width: 192, height: 64, hfov_deg: 82.0, mount: {x: 0.27, y: 0.33, z: 1.65, yaw_deg: -0.4, roll_deg: 0.3}}
  - {name: cam3, width: 192, height: 64, hfov_deg: 82.0, mount: {x: 0.27, y: -0.21, z: 1.65, pitch_deg: 0.5}}
