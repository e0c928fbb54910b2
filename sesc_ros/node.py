"""The `calibrator` rclpy node (entry point of `ros2 run sesc_ros calibrator`)."""

from __future__ import annotations

import argparse
import sys

USAGE = """\
ros2 run sesc_ros calibrator [--ros-args --params-file config/<preset>.yaml ...]

Subscribes to N camera image + CameraInfo topics and odometry, runs the SESC curriculum
in a background thread and publishes the pose of every camera in the reference camera's
optical frame on /sesc/extrinsics (geometry_msgs/TransformStamped, latched), plus /diagnostics.
"""


def _wants_help(argv: list[str]) -> bool:
    """True when --help/-h appears before any --ros-args section."""
    user_args = argv[: argv.index('--ros-args')] if '--ros-args' in argv else argv
    return any(a in ('-h', '--help') for a in user_args)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if _wants_help(argv):
        argparse.ArgumentParser(prog='calibrator', usage=USAGE).print_help()
        return 0
    print('calibrator: the live node is not implemented yet (see issue "The live node"); '
          'use `sesc calibrate BAG` once available.', file=sys.stderr)
    return 2


if __name__ == '__main__':
    sys.exit(main())
