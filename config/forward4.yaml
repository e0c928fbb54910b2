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
