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
