# Simulator rig: the ddad6 layout on a long vehicle (a van or small truck): six cameras, the rear
# three 3.6-4.2 m behind the front one, the side pairs 2 m apart. Issue 14's rig "with larger
# distances" for calibration from no prior; config/ddad6.yaml calibrates it (same camera names).
name: long6
reference: front
cameras:
  - {name: front,       width: 160, height: 96, hfov_deg: 70.0, mount: {x: 2.60, y: 0.00, z: 1.80, pitch_deg: 1.0, roll_deg: 0.3}}
  - {name: front_left,  width: 160, height: 96, hfov_deg: 95.0, mount: {x: 2.10, y: 1.00, z: 1.75, yaw_deg: 62.0, pitch_deg: 2.0, roll_deg: -0.8}}
  - {name: front_right, width: 160, height: 96, hfov_deg: 95.0, mount: {x: 2.10, y: -1.00, z: 1.75, yaw_deg: -61.0, pitch_deg: 1.5, roll_deg: 0.6}}
  - {name: back_left,   width: 160, height: 96, hfov_deg: 95.0, mount: {x: -1.00, y: 1.00, z: 1.70, yaw_deg: 128.0, pitch_deg: 2.5, roll_deg: 0.5}}
  - {name: back_right,  width: 160, height: 96, hfov_deg: 95.0, mount: {x: -1.00, y: -1.00, z: 1.70, yaw_deg: -127.0, pitch_deg: 2.0, roll_deg: -0.4}}
  - {name: back,        width: 160, height: 96, hfov_deg: 70.0, mount: {x: -1.60, y: 0.05, z: 1.85, yaw_deg: 180.0, pitch_deg: 3.0, roll_deg: 0.7}}
