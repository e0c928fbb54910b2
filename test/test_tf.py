"""tf2 in and out of the live node, over localhost DDS: TFMessage built into the venv, the rig's
start and lever arms read from a latched /tf_static tree, and the calibrated rig on /tf_static."""

import time

import numpy as np
import pytest
import rclpy
import yaml
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from nodetools import FRAMES, LATCHED, SAMPLE, node_params, wait_for
from rclpy.executors import SingleThreadedExecutor
from tf2_msgs.msg import TFMessage

from sesc_ros.ingest.rig_prior import NO_PRIOR
from sesc_ros.ingest.tf_tree import add_transforms, frame_in_root
from sesc_ros.outputs.groundtruth import read_ground_truth
from sesc_ros.outputs.results import FORMAT
from sesc_ros.ros.diagnostics import trainer_diagnostics
from sesc_ros.ros.executor import spin_in_thread, stop_spinning
from sesc_ros.ros.node import CalibratorNode
from sesc_ros.transforms import matrix_from_quaternion, quaternion_from_matrix, transform


def _stamped(parent: str, child: str, T: np.ndarray) -> TransformStamped:
    msg = TransformStamped()
    msg.header.frame_id, msg.child_frame_id = parent, child
    t, q = T[:3, 3], quaternion_from_matrix(T[:3, :3])
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = map(float, t)
    (msg.transform.rotation.x, msg.transform.rotation.y, msg.transform.rotation.z,
     msg.transform.rotation.w) = map(float, q)
    return msg


def _pose(tf) -> np.ndarray:
    r, t = tf.rotation, tf.translation
    return transform(matrix_from_quaternion([r.x, r.y, r.z, r.w]), np.array([t.x, t.y, t.z]))


@pytest.fixture
def ctx():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    if context.ok():
        rclpy.shutdown(context=context)


def test_tf_message_round_trip_reaches_a_late_subscriber(ctx):
    """tf2_msgs/TFMessage, built from its definition by scripts/build_interfaces.sh, over DDS."""
    pub_node = rclpy.create_node('sesc_tf_pub', context=ctx)
    sent = TFMessage(transforms=[_stamped('base_link', f'cam_{i}', transform(np.eye(3), np.array([i, 0.5, 1.5])))
                                 for i in range(3)])
    pub_node.create_publisher(TFMessage, '/tf_static', LATCHED).publish(sent)
    got: list[TFMessage] = []
    sub_node = rclpy.create_node('sesc_tf_sub', context=ctx)  # created after the publish: latched
    sub_node.create_subscription(TFMessage, '/tf_static', got.append, LATCHED)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(sub_node)
    assert wait_for(lambda: got, 20, poll=lambda: ex.spin_once(timeout_sec=0.1))
    assert [t.child_frame_id for t in got[0].transforms] == ['cam_0', 'cam_1', 'cam_2']
    assert got[0].transforms[2].transform.translation.x == 2.0
    ex.shutdown()


def _robot_tree():
    """The sample rig's mounting as a robot publishes it: base_link -> a mast -> the front cameras
    (two broadcasters, two latched messages), odometry in base_link."""
    truth = read_ground_truth(SAMPLE / 'ground_truth.yaml')
    T_base = {n: truth.camera(n).T_base_cam for n in FRAMES}
    T_base_mast = transform(np.eye(3), np.array([1.0, 0.0, 1.2]))
    front = [_stamped('mast', FRAMES[n], np.linalg.inv(T_base_mast) @ T_base[n]) for n in ('front', 'front_left')]
    rest = [_stamped('base_link', 'mast', T_base_mast)]
    rest += [_stamped('base_link', FRAMES[n], T_base[n]) for n in FRAMES if n not in ('front', 'front_left')]
    return truth, T_base, [TFMessage(transforms=front), TFMessage(transforms=rest)]


def _odometry() -> Odometry:
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = 'odom', 'base_link'
    msg.twist.twist.linear.x = 5.0
    return msg


def test_node_takes_its_prior_and_lever_arms_from_tf_static(ctx, tmp_path):
    truth, T_base, messages = _robot_tree()
    robot = rclpy.create_node('sesc_robot', context=ctx)
    for msg in messages:  # one latched publisher per broadcaster, as on a robot
        robot.create_publisher(TFMessage, '/tf_static', LATCHED).publish(msg)
    odom = robot.create_publisher(Odometry, '/odom', 10)
    node = CalibratorNode(context=ctx, parameter_overrides=node_params(
        [f'node.save_dir={tmp_path}', 'node.tf_wait_s=20.0', 'node.publish_rate_hz=20.0']))
    spin_thread, executor = spin_in_thread(node, ctx)
    try:
        assert node.trainer is None  # not before the tree (and the odometry's frame) is known
        assert wait_for(lambda: node.trainer is not None, 20, poll=lambda: (odom.publish(_odometry()),
                                                                            time.sleep(0.05)))
        assert all(src == f'/tf_static ({FRAMES[n]} in base_link)' for n, src in node.rig_prior.sources.items())
        gt = truth.extrinsics()  # T_cam_from_front
        for n in FRAMES:
            assert np.allclose(node.prior[n], gt[n], atol=1e-6), n
            assert node.pipeline.levers[node.names.index(n)] == pytest.approx(T_base[n][:3, 3], abs=1e-6)
        assert "its /tf_static position in 'base_link'" in node.rig_prior.lever_note
        snap = node.trainer.snapshot()
        assert all(np.allclose(snap.extrinsics[n], gt[n], atol=1e-5) for n in FRAMES)  # the start, untrained
        cams = [s for s in trainer_diagnostics(node, snap).status if 'camera' in s.name]
        assert all(next(kv.value for kv in s.values if kv.key == 'prior_source').startswith('/tf_static')
                   for s in cams)
    finally:
        stop_spinning(node, executor, ctx, spin_thread)


def test_prior_file_overrides_tf_static_and_a_missing_tree_times_out(ctx, tmp_path):
    """A prior file covering some cameras wins for those; the tree gives the rest. With no tree at
    all the node starts after node.tf_wait_s from the default start, and says so."""
    truth, _, messages = _robot_tree()
    gt = truth.extrinsics()
    off = transform(np.eye(3), np.array([0.3, 0.0, 0.0]))
    doc = {'format': FORMAT, 'reference': 'front',
           'cameras': [{'name': n, 'T_cam_from_ref': (off @ gt[n] if n == 'back' else gt[n]).tolist()}
                       for n in ('front', 'back')]}
    (tmp_path / 'calibration.yaml').write_text(yaml.safe_dump(doc))
    robot = rclpy.create_node('sesc_robot', context=ctx)
    for msg in messages:
        robot.create_publisher(TFMessage, '/tf_static', LATCHED).publish(msg)
    node = CalibratorNode(context=ctx, parameter_overrides=node_params(
        [f'node.save_dir={tmp_path}', 'node.tf_wait_s=20.0', f'ingest.prior_file={tmp_path}',
         'ingest.lever_arm=false']))
    spin_thread, executor = spin_in_thread(node, ctx)
    try:
        assert wait_for(lambda: node.trainer is not None, 20)
        assert node.rig_prior.sources['back'].startswith('prior file')
        assert np.allclose(node.prior['back'], off @ gt['back'])
        assert node.rig_prior.sources['front_left'].startswith('/tf_static')
        assert np.allclose(node.prior['front_left'], gt['front_left'], atol=1e-6)
    finally:
        stop_spinning(node, executor, ctx, spin_thread)

    ctx2 = rclpy.Context()
    rclpy.init(context=ctx2)
    node = CalibratorNode(context=ctx2, parameter_overrides=node_params(
        [f'node.save_dir={tmp_path}', 'node.tf_wait_s=0.5', 'node.publish_rate_hz=20.0', 'tf_topic=/tf_nobody']))
    spin_thread, executor = spin_in_thread(node, ctx2)
    try:
        t0 = time.monotonic()
        waiting = trainer_diagnostics(node, None).status[0]
        assert 'waiting for /tf_nobody' in waiting.message
        assert wait_for(lambda: node.trainer is not None, 10) and time.monotonic() - t0 >= 0.3
        assert set(node.rig_prior.sources.values()) == {NO_PRIOR} and node.prior is None
    finally:
        stop_spinning(node, executor, ctx2, spin_thread)


def test_calibrated_rig_on_tf_static_reaches_a_late_subscriber(ctx, tmp_path):
    """node.publish_tf_static: one latched TFMessage with every camera (reference -> camera), which
    a tf2 listener joins to the rest of the tree."""
    truth = read_ground_truth(SAMPLE / 'ground_truth.yaml')
    gt = truth.extrinsics()
    doc = {'format': FORMAT, 'reference': 'front', 'cameras': [{'name': n, 'T_cam_from_ref': gt[n].tolist()}
                                                              for n in FRAMES]}
    (tmp_path / 'calibration.yaml').write_text(yaml.safe_dump(doc))
    node = CalibratorNode(context=ctx, parameter_overrides=node_params(
        [f'node.save_dir={tmp_path}', f'ingest.prior_file={tmp_path}', 'node.publish_tf_static=true',
         'ingest.lever_arm=false', 'node.publish_rate_hz=20.0']))
    spin_thread, executor = spin_in_thread(node, ctx)
    try:
        time.sleep(0.5)  # the node has published before the subscriber exists
        got: list[TFMessage] = []
        late = rclpy.create_node('sesc_tf_late', context=ctx)
        late.create_subscription(TFMessage, '/tf_static', got.append, LATCHED)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(late)
        assert wait_for(lambda: got, 20, poll=lambda: ex.spin_once(timeout_sec=0.1))
        edges: dict = {}
        add_transforms(edges, got[-1].transforms)
        assert {t.child_frame_id for t in got[-1].transforms} == set(FRAMES.values())
        for n, frame in FRAMES.items():
            root, T_ref_cam = frame_in_root(edges, frame)
            assert root == 'cam_front' and np.allclose(T_ref_cam, np.linalg.inv(gt[n]), atol=1e-6)
        ex.shutdown()
    finally:
        stop_spinning(node, executor, ctx, spin_thread)
