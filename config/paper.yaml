# The paper-sized preset (for a GPU): ResNet18 encoders, 640x384 input, 4 loss scales, the paper's
# stage lengths expressed in steps for a ~2000-sample drive at batch 4. Add the cameras of your rig
# (see ddad6.yaml) or let `sesc calibrate` discover them from the bag.
calibrator:
  ros__parameters:
    model:
      height: 384
      width: 640
      encoder_channels: [64, 64, 128, 256, 512]
      encoder_blocks: [2, 2, 2, 2]
      decoder_channels: [16, 32, 64, 128, 256]
      scales: 4
      focal_ref: 500.0
    train:
      device: auto
      batch_size: 4
      threads: 4
      stages:
        monodepth: {steps: 7500, lr_nets: 8.0e-5}
        rotation: {steps: 2000, lr_extrinsics: 0.1}
        extrinsics: {steps: 5000, lr_nets: 2.0e-4, lr_extrinsics: 1.0e-3}
        end_to_end: {steps: 2500, lr_nets: 1.0e-5, lr_extrinsics: 1.0e-4}
