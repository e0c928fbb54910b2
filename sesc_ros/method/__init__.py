"""The SESC method: geometry, the learnable rig, networks, losses, the curriculum and its trainer (no ROS)."""
