# sesc_ros configuration for a DDAD-like 6-camera rig (the simulator's `ddad6` preset).
# One file for both front ends:
#   ros2 run sesc_ros calibrator --ros-args --params-file config/ddad6.yaml
#   sesc calibrate BAG --config config/ddad6.yaml
calibrator:
  ros__parameters:
    reference: front
    odometry_topic: /odom
    odometry_type: nav_msgs/msg/Odometry
    cameras:
      names: [front, front_left, front_right, back_left, back_right, back]
      front:       {image_topic: /cameras/front/image_raw/compressed, info_topic: /cameras/front/camera_info,
                    frame_id: cam_front, neighbors: [front_left, front_right]}
      # live node: add `position: [x, y, z]` (metres in the odometry's frame, e.g. base_link, from the
      # URDF) to every camera for the velocity scaling's lever arm; bags take it from /tf_static
      front_left:  {image_topic: /cameras/front_left/image_raw/compressed, info_topic: /cameras/front_left/camera_info,
                    frame_id: cam_front_left, neighbors: [front, back_left]}
      front_right: {image_topic: /cameras/front_right/image_raw/compressed, info_topic: /cameras/front_right/camera_info,
                    frame_id: cam_front_right, neighbors: [front, back_right]}
      back_left:   {image_topic: /cameras/back_left/image_raw/compressed, info_topic: /cameras/back_left/camera_info,
                    frame_id: cam_back_left, backward: true, neighbors: [front_left, back]}
      back_right:  {image_topic: /cameras/back_right/image_raw/compressed, info_topic: /cameras/back_right/camera_info,
                    frame_id: cam_back_right, backward: true, neighbors: [front_right, back]}
      back:        {image_topic: /cameras/back/image_raw/compressed, info_topic: /cameras/back/camera_info,
                    frame_id: cam_back, backward: true, neighbors: [back_left, back_right]}
    model:
      height: 96
      width: 160
    train:
      threads: 0                   # auto: every core offline, all but one in the live node
      init_checkpoint: checkpoints/stage1_ddad6_96x160.pt
