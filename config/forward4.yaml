# sesc_ros configuration for a KITTI-like forward rig of four cameras (the simulator's
# config/sim_rigs/forward4.yaml): every camera overlaps every other; otherwise as config/stereo.yaml.
calibrator:
  ros__parameters:
    reference: cam0
    odometry_topic: /odom
    cameras:
      names: [cam0, cam1, cam2, cam3]
      cam0: {image_topic: /cameras/cam0/image_raw/compressed, info_topic: /cameras/cam0/camera_info,
             frame_id: cam_cam0, neighbors: [cam1, cam2, cam3]}
      cam1: {image_topic: /cameras/cam1/image_raw/compressed, info_topic: /cameras/cam1/camera_info,
             frame_id: cam_cam1, neighbors: [cam0, cam2, cam3]}
      cam2: {image_topic: /cameras/cam2/image_raw/compressed, info_topic: /cameras/cam2/camera_info,
             frame_id: cam_cam2, neighbors: [cam0, cam1, cam3]}
      cam3: {image_topic: /cameras/cam3/image_raw/compressed, info_topic: /cameras/cam3/camera_info,
             frame_id: cam_cam3, neighbors: [cam0, cam1, cam2]}
    model:
      height: 64
      width: 192
    train:
      threads: 0                   # auto: every core offline, all but one in the live node
      init_checkpoint: checkpoints/stage1_ddad6_96x160.pt   # depth/pose nets transfer; fine-tune stage 1
      stages:
        # config/stereo.yaml's two settings, for its reasons (the comments there). On this rig's one
        # drive the polish's depth scale was neutral (0.0034 m / 0.028 deg, fixed depth 0.030 deg): six
        # overlaps of four baselines pin the scale (docs/benchmarks.md "Session 37").
        end_to_end: {average_nets: 150}
        polish: {depth_scale: camera}
