# sesc_ros configuration for a KITTI-like forward stereo pair (the simulator's `stereo` preset).
calibrator:
  ros__parameters:
    reference: left
    odometry_topic: /odom
    cameras:
      names: [left, right]
      left:  {image_topic: /cameras/left/image_raw/compressed, info_topic: /cameras/left/camera_info,
              frame_id: cam_left, neighbors: [right]}
      right: {image_topic: /cameras/right/image_raw/compressed, info_topic: /cameras/right/camera_info,
              frame_id: cam_right, neighbors: [left]}
    model:
      height: 64
      width: 192
    train:
      threads: 0                   # auto: every core offline, all but one in the live node
      init_checkpoint: checkpoints/stage1_ddad6_96x160.pt   # depth/pose nets transfer; fine-tune stage 1
      stages:
        # the polish sets the baseline at the frozen depth's scale: freeze the mean of stage 4's networks
        # over its last 150 steps, not its last, noisy iterate. Two held-out drives, three training
        # seeds each: 6.1 mm / 0.041 deg -> 4.8 mm / 0.026 deg, along the baseline 3.8 -> 1.5 mm.
        # Not the table's default: on the ddad6 surround rig it turned the cameras 0.06 deg further
        # (docs/benchmarks.md "Session 30").
        end_to_end: {average_nets: 150}
        # ... and the polish scales the frozen depth of each camera to the velocity's metric scale (the
        # temporal term): a pair's one overlap reads the baseline's length at the depth's scale, and the
        # trained depth is 1-2 % short (scripts/depth_band_probe.py). Three drives, from the same states
        # after stage 4: 3.2 / 4.6 / 6.8 mm -> 1.3 / 4.9 / 5.1 mm at the same rotation, the polish 15 s
        # longer. Not the table's default: on the ddad6 surround rig it did not help (0.204 -> 0.210
        # deg; docs/benchmarks.md "Session 37").
        polish: {depth_scale: camera}
