"""The live node with real rclpy over localhost DDS: a bag played into it through publishers."""

import threading
import time

import numpy as np
import pytest
import rclpy
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from nodetools import FRAMES, LATCHED, SAMPLE, node_params, wait_for
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, CompressedImage
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from sesc_ros.ingest.bag_source import open_bag
from sesc_ros.outputs.groundtruth import read_ground_truth
from sesc_ros.outputs.results import FORMAT, evaluate_table
from sesc_ros.ros.executor import spin_in_thread
from sesc_ros.ros.node import CalibratorNode
from sesc_ros.transforms import matrix_from_quaternion, transform

TYPES = {'sensor_msgs/msg/CompressedImage': CompressedImage, 'sensor_msgs/msg/CameraInfo': CameraInfo,
         'nav_msgs/msg/Odometry': Odometry}


def _params(save_dir):
    """A tiny curriculum, played reliably."""
    return node_params(['node.input_qos=reliable', 'node.min_samples=25', 'node.publish_rate_hz=10.0',
                        f'node.save_dir={save_dir}', 'node.after_convergence=idle',
                        'train.stages.monodepth.steps=10', 'train.stages.rotation.steps=50',
                        'train.stages.extrinsics.steps=5', 'train.stages.end_to_end.steps=3',
                        'train.stages.polish.steps=2'])


def test_node_end_to_end(tmp_path):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = CalibratorNode(context=ctx, parameter_overrides=_params(tmp_path / 'live'))
    spin_thread, executor = spin_in_thread(node, ctx)
    player = rclpy.create_node('sesc_test_player', context=ctx)
    diag_log: list[tuple[float, int, str]] = []  # (bag time, trainer level, message) while playing
    stale_log: list[int] = []  # trainer levels after the bag ended
    bag_time = [0.0]
    playing = [True]

    def on_diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            values = {kv.key: kv.value for kv in s.values}
            if s.name.endswith('trainer') and 'speed_mps' in values:  # (not while waiting for /tf_static)
                level = s.level[0] if isinstance(s.level, bytes) else s.level
                speed = float(values['speed_mps'])
                if playing[0]:
                    diag_log.append((bag_time[0], level, s.message, speed))
                else:
                    stale_log.append(level)

    watcher = rclpy.create_node('sesc_test_watcher', context=ctx)
    watcher.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    w_exec = rclpy.executors.SingleThreadedExecutor(context=ctx)
    w_exec.add_node(watcher)
    w_thread = threading.Thread(target=w_exec.spin, daemon=True)
    w_thread.start()
    try:
        reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        with open_bag(SAMPLE) as reader:
            # the rig's mounting, latched as robot_state_publisher would: the node's prior and lever arms
            tf_pub = player.create_publisher(TFMessage, '/tf_static', LATCHED)
            tf_conns = [c for c in reader.connections if c.topic == '/tf_static']
            for _conn, _, raw in reader.messages(connections=tf_conns):
                tf_pub.publish(deserialize_message(bytes(raw), TFMessage))
            conns = [c for c in reader.connections if c.msgtype in TYPES]
            pubs = {c.topic: player.create_publisher(TYPES[c.msgtype], c.topic, reliable) for c in conns}
            assert wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 20)
            traj = np.loadtxt(SAMPLE / 'trajectory.csv', delimiter=',')
            frame_t, frame_v = (traj[:, 0] - traj[0, 0]) * 1e-9 + 0.2, traj[:, 4]
            pause_at = frame_t[np.argmin(np.where(frame_t > 2.0, frame_v, np.inf))]  # middle of the stop
            start_wall, first, paused = time.monotonic(), None, False
            sent = {'sensor_msgs/msg/CompressedImage': 0, 'nav_msgs/msg/Odometry': 0, 'sensor_msgs/msg/CameraInfo': 0}
            for conn, t, raw in reader.messages(connections=conns):
                first = first or t
                bag_time[0] = (t - first) * 1e-9
                if not paused and bag_time[0] > pause_at:
                    # hold the standstill 1 s longer (below the 2 s STALE limit) so that several
                    # diagnostics are published while the node sees the vehicle stopped
                    time.sleep(1.0)
                    start_wall += 1.0
                    paused = True
                delay = bag_time[0] - (time.monotonic() - start_wall)  # at the recorded rate
                if delay > 0:
                    time.sleep(delay)
                pubs[conn.topic].publish(deserialize_message(bytes(raw), TYPES[conn.msgtype]))
                sent[conn.msgtype] += 1
        time.sleep(0.3)
        playing[0] = False
        assert wait_for(lambda: node.trainer is not None and node.trainer.finished, 240), (
            f'curriculum did not finish: {node.pipeline.stats.as_dict() if node.pipeline else node.awaiting}')
        assert all(src.startswith('/tf_static') for src in node.rig_prior.sources.values()), node.rig_prior.sources
        assert 'its /tf_static position' in node.rig_prior.lever_note
        time.sleep(0.5)

        # the stop was reported as WARN while the vehicle stood, driving again as OK; judged on the
        # speed the node itself had seen when it published (DDS latency varies with machine load)
        stale = DiagnosticStatus.STALE[0]
        during = [lvl for _, lvl, _, v in diag_log if v < 0.5 and lvl != stale]
        stop_end = frame_t[frame_v < 0.5].max()
        after = [lvl for t, lvl, _, v in diag_log if t > stop_end and v > 4.0]
        assert during and all(lvl == DiagnosticStatus.WARN[0] for lvl in during), diag_log
        assert after and after[-1] == DiagnosticStatus.OK[0], diag_log[-5:]
        stats = node.pipeline.stats.as_dict()
        assert stats['dropped']['stopped'] > 0, stats
        # a reliable replay loses (next to) nothing: the executor keeps up while the trainer thread runs.
        # Starved by the GIL (Python's 5 ms switch interval) it lost 10-60 %; 1 % leaves room for one
        # stall of a loaded CI machine, which a KEEP_LAST(50) queue cannot absorb at 50 Hz odometry
        # (messages before /tf_static had mounted the rig are counted apart: they make no samples)
        received = sum(stats['images'].values()) + stats['dropped'].get('no_camera_info', 0) + node.awaiting['images']
        assert received >= 0.99 * sent['sensor_msgs/msg/CompressedImage'], (sent, stats)
        assert stats['velocities'] + node.awaiting['velocities'] >= 0.99 * sent['nav_msgs/msg/Odometry'], (sent, stats)
        assert wait_for(lambda: DiagnosticStatus.STALE[0] in stale_log, 10)  # inputs stopped -> STALE

        # a late subscriber still gets the latched extrinsics, frame ids and direction right
        got: list[TransformStamped] = []
        late = rclpy.create_node('sesc_test_late', context=ctx)
        latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        late.create_subscription(TransformStamped, '/sesc/extrinsics', got.append, latched)
        l_exec = rclpy.executors.SingleThreadedExecutor(context=ctx)
        l_exec.add_node(late)
        deadline = time.monotonic() + 20
        while len(got) < len(FRAMES) and time.monotonic() < deadline:
            l_exec.spin_once(timeout_sec=0.1)
        by_child = {m.child_frame_id: m for m in got}
        assert set(by_child) == set(FRAMES.values()) and len(got) == len(FRAMES), [m.child_frame_id for m in got]
        assert all(m.header.frame_id == 'cam_front' for m in got)
        snap = node.trainer.snapshot()
        for name in ('front_left', 'back'):
            tr = by_child[FRAMES[name]].transform
            pose = transform(matrix_from_quaternion([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w]),
                             np.array([tr.translation.x, tr.translation.y, tr.translation.z]))
            assert np.allclose(pose, np.linalg.inv(snap.extrinsics[name]), atol=1e-5)  # pose of child in parent

        # ~/save writes a result that `sesc evaluate` reads
        client = late.create_client(Trigger, '/calibrator/save')
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(Trigger.Request())
        while not future.done():
            l_exec.spin_once(timeout_sec=0.1)
        assert future.result().success, future.result().message
        table, errs = evaluate_table(tmp_path / 'live', read_ground_truth(SAMPLE / 'ground_truth.yaml'))
        assert [e.name for e in errs] == [n for n in FRAMES if n != 'front'] and 'average' in table
        assert (tmp_path / 'live' / 'convergence.png').exists()
    finally:
        node.shutdown()
        executor.shutdown()
        w_exec.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    spin_thread.join(10)
    assert not node.thread.alive
    assert not [t for t in threading.enumerate() if t.name == 'sesc-trainer']


def test_node_starts_from_a_saved_calibration(tmp_path):
    """ingest.prior_file: a calibration saved against another reference camera is re-expressed in the
    node's reference, published latched before any training, and a missing file is a clear error.
    With use_sim_time the publications follow /clock (a bag played with --clock). Camera positions
    given as parameters (the URDF's mounting) become the velocity scaling's lever arms."""
    truth = read_ground_truth(SAMPLE / 'ground_truth.yaml')
    gt = truth.extrinsics()  # T_cam_from_front
    positions = {n: truth.camera(n).T_base_cam[:3, 3] for n in FRAMES}
    to_front = np.linalg.inv(gt['front_left'])  # T_front_from_frontleft
    doc = {'format': FORMAT, 'reference': 'front_left',
           'cameras': [{'name': n, 'T_cam_from_ref': (gt[n] @ to_front).tolist()} for n in FRAMES]}
    (tmp_path / 'calibration.yaml').write_text(yaml.safe_dump(doc))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        params = _params(tmp_path / 'live') + [Parameter('ingest.prior_file', value=str(tmp_path)),
                                               Parameter('use_sim_time', value=True)]
        params += [Parameter(f'cameras.{n}.position', value=p.tolist()) for n, p in positions.items()]
        node = CalibratorNode(context=ctx, parameter_overrides=params)
        for n, lever in zip(node.names, node.pipeline.levers, strict=True):
            assert lever == pytest.approx(positions[n])
        spin_thread, executor = spin_in_thread(node, ctx)
        got: list[TransformStamped] = []
        late = rclpy.create_node('sesc_test_prior', context=ctx)
        late.create_subscription(TransformStamped, '/sesc/extrinsics', got.append, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        l_exec = rclpy.executors.SingleThreadedExecutor(context=ctx)
        l_exec.add_node(late)
        clock = late.create_publisher(Clock, '/clock', 10)
        deadline, sim_s = time.monotonic() + 20, 1000.0
        while len(got) < len(FRAMES) and time.monotonic() < deadline:
            sim_s += 0.05  # simulated time advancing as a bag played with --clock would
            clock.publish(Clock(clock=Time(sec=int(sim_s), nanosec=int(sim_s % 1 * 1e9))))
            l_exec.spin_once(timeout_sec=0.05)
        assert len(got) == len(FRAMES) and all(1000 <= m.header.stamp.sec <= sim_s for m in got), got
        for name in ('front_left', 'back'):
            tr = {m.child_frame_id: m.transform for m in got}[FRAMES[name]]
            pose = transform(matrix_from_quaternion([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w]),
                             np.array([tr.translation.x, tr.translation.y, tr.translation.z]))
            assert np.allclose(pose, np.linalg.inv(gt[name]), atol=1e-6)
        node.shutdown()
        executor.shutdown()
        spin_thread.join(10)
        node.destroy_node()
        bad = _params(tmp_path / 'live') + [Parameter('ingest.prior_file', value=str(tmp_path / 'missing'))]
        with pytest.raises(ValueError, match='ingest.prior_file'):
            CalibratorNode(context=ctx, parameter_overrides=bad)
    finally:
        rclpy.shutdown(context=ctx)
