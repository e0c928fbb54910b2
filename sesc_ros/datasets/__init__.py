"""Converters of public datasets into rosbag2 bags with ground truth (KITTI raw)."""
