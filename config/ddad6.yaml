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
      stages:
        # the polish at twice the training resolution where the cameras' images hold it (a bag recorded
        # at the training resolution polishes at 1x, and says so), turning the cameras at a tenth of its
        # rate (method/curriculum.py HIRES_ROTATION_RATE). Two drives rendered at 320 x 192, three
        # sample orders each, from the same states after stage 4: 1x 0.0143 m / 0.252 deg and 0.0222 / 0.166,
        # 2x 0.0134 m / 0.140 deg and 0.0180 / 0.162, about 2.5 minutes more (docs/benchmarks.md "Session 40").
        # Not the stereo rigs': there the 2x polish gained nothing over the per-camera depth scale
        # ("Session 38").
        polish: {resolution: 2}
