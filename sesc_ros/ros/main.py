"""Entry point of `ros2 run sesc_ros calibrator`: answers --help before importing rclpy or torch."""

from __future__ import annotations

import argparse
import sys

USAGE = """\
ros2 run sesc_ros calibrator [--ros-args --params-file config/<preset>.yaml ...]

Subscribes to N camera image + CameraInfo topics and odometry, runs the SESC curriculum
in a background thread and publishes the pose of every camera in the reference camera's
optical frame on /sesc/extrinsics (geometry_msgs/TransformStamped, latched), plus /diagnostics.
Services: ~/save (write the results folder), ~/reset (restart the calibration).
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
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from .executor import make_executor
    from .node import CalibratorNode

    rclpy.init(args=[sys.argv[0], *argv])
    node = None
    try:
        node = CalibratorNode()
        executor = make_executor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f'calibrator: error: {exc}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
