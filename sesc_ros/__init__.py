"""sesc_ros: targetless extrinsic self-calibration of multi-camera rigs (SESC) for ROS 2."""

__version__ = '0.1.0'
