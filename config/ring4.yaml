# sesc_ros configuration for the simulator's ring4 rig (config/sim_rigs/ring4.yaml): four 110-deg
# cameras, one per side of a van. The shipped networks never saw this rig (docs/benchmarks.md).
calibrator:
  ros__parameters:
    reference: front
    odometry_topic: /odom
    cameras:
      names: [front, left, right, back]
      front: {image_topic: /cameras/front/image_raw/compressed, info_topic: /cameras/front/camera_info,
              frame_id: cam_front, neighbors: [left, right]}
      left:  {image_topic: /cameras/left/image_raw/compressed, info_topic: /cameras/left/camera_info,
              frame_id: cam_left, neighbors: [front, back]}
      right: {image_topic: /cameras/right/image_raw/compressed, info_topic: /cameras/right/camera_info,
              frame_id: cam_right, neighbors: [front, back]}
      back:  {image_topic: /cameras/back/image_raw/compressed, info_topic: /cameras/back/camera_info,
              frame_id: cam_back, backward: true, neighbors: [left, right]}
    model:
      height: 96
      width: 160
    train:
      threads: 0                   # auto: every core offline, all but one in the live node
      init_checkpoint: checkpoints/stage1_ddad6_96x160.pt   # trained on ddad6: fine-tuned in stage 1
