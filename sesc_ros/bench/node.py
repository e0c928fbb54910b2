"""`sesc bench node BAG`: play a bag into the live node through DDS publishers (in one process,
localhost discovery), wait for the curriculum, and report accuracy, callback latency, drops and
trainer speed."""

from __future__ import annotations

import json
import resource
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from ..config import apply_overrides


def bench_node(bag: str, config: str, overrides: list[str], rate: float = 1.0, timeout_s: float = 1800.0,
               out_dir: str = 'out/bench_node', use_prior: bool = True) -> dict:
    """With ``use_prior`` the bag's /tf_static is published latched first (as robot_state_publisher
    would) and the node starts from it, as `sesc calibrate` does from the bag itself."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image

    from ..calibrate import ground_truth_for
    from ..config import load_config
    from ..ingest.bag_source import open_bag, resolve_cameras
    from ..outputs.evaluation import extrinsic_errors, format_table, mean_errors
    from ..outputs.groundtruth import read_ground_truth
    from ..ros.executor import spin_in_thread, stop_spinning
    from ..ros.node import CalibratorNode

    cfg = load_config(config, overrides)
    extra = [f'node.save_dir={out_dir}', 'node.input_qos=reliable', 'node.after_convergence=idle']
    prior_note = 'prior: the bag\'s /tf_static, published latched' if use_prior else 'no prior'
    if not use_prior:
        extra.append('ingest.use_prior=false')
    params = [Parameter(k, value=v) for k, v in node_parameters(config, overrides + extra)]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = CalibratorNode(context=ctx, parameter_overrides=params)
    spin_thread, executor = spin_in_thread(node, ctx)
    player = rclpy.create_node('sesc_bench_player', context=ctx)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    t_start = time.monotonic()
    try:
        with open_bag(bag) as reader:
            cams = resolve_cameras(reader, cfg)
            topics = {cfg.odometry_topic} | {t for c in cfg.cameras for t in (c.image_topic, c.info_topic)}
            conns = [c for c in reader.connections if c.topic in topics]
            known = {'sensor_msgs/msg/Image': Image, 'sensor_msgs/msg/CompressedImage': CompressedImage,
                     'sensor_msgs/msg/CameraInfo': CameraInfo, 'nav_msgs/msg/Odometry': Odometry,
                     'geometry_msgs/msg/TwistStamped': TwistStamped}
            types = {c.msgtype: known[c.msgtype] for c in conns}
            pubs = {c.topic: player.create_publisher(types[c.msgtype], c.topic, qos) for c in conns}
            tf_conns = [c for c in reader.connections if c.topic == cfg.tf_topic]
            if use_prior and tf_conns:
                from tf2_msgs.msg import TFMessage
                tf_pub = player.create_publisher(TFMessage, cfg.tf_topic, QoSProfile(
                    depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
                for _conn, _, data in reader.messages(connections=tf_conns):
                    tf_pub.publish(deserialize_message(bytes(data), TFMessage))
            deadline = time.monotonic() + 30
            while not all(p.get_subscription_count() for p in pubs.values()) and time.monotonic() < deadline:
                time.sleep(0.05)
            first, wall0, sent = None, time.monotonic(), 0
            for conn, t, data in reader.messages(connections=conns):
                first = first or t
                delay = (t - first) * 1e-9 / rate - (time.monotonic() - wall0)
                if delay > 0:
                    time.sleep(delay)
                pubs[conn.topic].publish(deserialize_message(bytes(data), types[conn.msgtype]))
                sent += 1
            play_s = time.monotonic() - wall0
        steps_at_end_of_play = node.trainer.global_step
        while not node.trainer.finished and time.monotonic() - t_start < timeout_s and not node.thread.error:
            time.sleep(1.0)
        snap = node.trainer.snapshot()
        gt = ground_truth_for(read_ground_truth(Path(bag) / 'ground_truth.yaml'), cams)
        errs = extrinsic_errors(snap.extrinsics, gt.extrinsics(), cfg.reference_name)
        lat = np.asarray(node.callback_seconds) * 1e3
        stats = node.pipeline.stats.as_dict()
        result = {
            'messages_sent': sent, 'play_seconds': round(play_s, 1), 'rate': rate,
            'callback_ms_p50': round(float(np.percentile(lat, 50)), 2),
            'callback_ms_p99': round(float(np.percentile(lat, 99)), 2),
            'images_received': sum(stats['images'].values()), 'samples': stats['samples'], 'dropped': stats['dropped'],
            'buffer_evicted': node.buffer.evicted, 'buffer_mb': round(node.buffer.nbytes / 1e6, 1),
            'buffer_policy': node.buffer.policy, 'buffer_samples': len(node.buffer),
            'buffer_turning_fraction': round(turning_fraction(node.buffer), 3),
            'max_rss_mb': round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            'trainer_steps_during_play': steps_at_end_of_play, 'trainer_steps': snap.global_step,
            'seconds_to_finish': round(time.monotonic() - t_start, 1), 'trainer_error': node.thread.error,
            'prior': prior_note, 'mean_translation_m': mean_errors(errs)[0], 'mean_rotation_deg': mean_errors(errs)[1],
        }
        print(format_table(errs, f'live node: errors against ground truth ({prior_note})'))
        print(json.dumps(result, indent=2))
        return result
    finally:
        stop_spinning(node, executor, ctx, spin_thread)
        assert not [t for t in threading.enumerate() if t.name == 'sesc-trainer']


def turning_fraction(buffer) -> float:
    """Share of the held samples taken while turning (|yaw rate| above the straight bin's edge)."""
    from ..ingest.sample_buffer import YAW_EDGES

    n = len(buffer)
    return sum(abs(buffer[i].yaw_rate) > YAW_EDGES[2] for i in range(n)) / max(n, 1)


def node_parameters(config: str, overrides: list[str]) -> list[tuple[str, object]]:
    """(name, value) ROS parameters of a `calibrator: ros__parameters:` file with ``--set`` overrides."""
    from ..ros.parameters import float_fields

    raw = yaml.safe_load(Path(config).read_text())['calibrator']['ros__parameters']
    floats = float_fields()
    out = []
    for k, v in _flatten(apply_overrides(raw, overrides)).items():
        parts = k.split('.')
        pattern = '.'.join(['cameras', '*', *parts[2:]]) if parts[0] == 'cameras' and len(parts) > 2 else k
        out.append((k, float(v) if pattern in floats and isinstance(v, int) and not isinstance(v, bool) else v))
    return out


def _flatten(d: dict, prefix: str = '') -> dict:
    out = {}
    for k, v in d.items():
        key = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(_flatten(v, key + '.'))
        else:
            out[key] = v
    return out
