"""The package installs as ROS 2 expects: ament index, `ros2 run` path, real rclpy."""

import os
import subprocess
import time

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from conftest import SESC


def test_calibrator_resolves_like_ros2_run():
    prefix = get_package_prefix('sesc_ros')
    exe = os.path.join(prefix, 'lib', 'sesc_ros', 'calibrator')
    assert os.access(exe, os.X_OK), exe
    out = subprocess.run([exe, '--help'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert '/sesc/extrinsics' in out.stdout


def test_share_has_package_xml():
    share = get_package_share_directory('sesc_ros')
    with open(os.path.join(share, 'package.xml')) as f:
        assert '<build_type>ament_python</build_type>' in f.read()


def test_sesc_cli_help_lists_subcommands():
    out = subprocess.run([SESC, '--help'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    assert 'demo' in out.stdout


def test_rclpy_publisher_subscriber_exchange():
    import rclpy
    from geometry_msgs.msg import TransformStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('sesc_test_exchange', context=context)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        pub = node.create_publisher(TransformStamped, '/sesc_test/tf', qos)
        msg = TransformStamped()
        msg.header.frame_id = 'cam_front'
        msg.child_frame_id = 'cam_left'
        msg.transform.translation.x = 0.54
        msg.transform.rotation.w = 1.0
        pub.publish(msg)
        got: list[TransformStamped] = []
        node.create_subscription(TransformStamped, '/sesc_test/tf', got.append, qos)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 20.0
        while not got and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert got, 'latched message never arrived'
        assert got[0].child_frame_id == 'cam_left'
        assert abs(got[0].transform.translation.x - 0.54) < 1e-12
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
