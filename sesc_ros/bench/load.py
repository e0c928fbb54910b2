"""`sesc bench load`: the live node under a camera-driver load it cannot shape.

A separate publisher process (like real camera drivers) sends N cameras of JPEG images at a
given size and rate with CameraInfo, plus odometry at 100 Hz, stamped with the wall clock; the
node runs in this process with the executor of `ros2 run`. Reported: image-callback latency
p50/p99, messages lost (sent - received) per kind, sample-buffer peak against its ceiling,
evictions, trainer steps/s while ingesting, and peak RSS.

The images are real photographs (scikit-image's bundled samples), cropped differently per camera
and frame so that every JPEG is a fresh decode; they are not a consistent scene, so the figures
are about speed and memory, never accuracy.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class LoadSpec:
    cameras: list[tuple[str, str, str]]  # (name, image topic, camera_info topic)
    rate_hz: float = 10.0
    width: int = 640
    height: int = 384
    odom_rate_hz: float = 100.0
    odom_topic: str = '/odom'
    seconds: float = 30.0
    speed_mps: float = 10.0
    distinct_frames: int = 16            # JPEGs pre-encoded per camera, cycled


def _jpegs(spec: LoadSpec, cam_index: int) -> list[bytes]:
    """Distinct 640x384-ish crops of real photographs, JPEG quality 90."""
    import cv2
    from skimage import data as skdata

    photos = [skdata.coffee(), skdata.chelsea(), skdata.rocket(), skdata.astronaut(), skdata.immunohistochemistry()]
    rng = np.random.default_rng(cam_index)
    out = []
    for k in range(spec.distinct_frames):
        img = photos[(cam_index + k) % len(photos)]
        scale = max(spec.width / img.shape[1], spec.height / img.shape[0]) * rng.uniform(1.05, 1.4)
        big = cv2.resize(img, (math.ceil(img.shape[1] * scale), math.ceil(img.shape[0] * scale)))
        y = int(rng.integers(0, big.shape[0] - spec.height + 1))
        x = int(rng.integers(0, big.shape[1] - spec.width + 1))
        crop = np.ascontiguousarray(big[y:y + spec.height, x:x + spec.width, ::-1])
        ok, enc = cv2.imencode('.jpg', crop, [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        out.append(enc.tobytes())
    return out


def publish(spec: LoadSpec) -> dict:
    """Publisher process: send the load at wall-clock rate, return what was sent."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, CompressedImage

    rclpy.init()
    node = rclpy.create_node('sesc_load_publisher')
    jpegs = [_jpegs(spec, i) for i in range(len(spec.cameras))]
    f = 0.9 * spec.width
    img_pubs = [node.create_publisher(CompressedImage, topic, qos_profile_sensor_data) for _, topic, _ in spec.cameras]
    info_pubs = [node.create_publisher(CameraInfo, topic, qos_profile_sensor_data) for _, _, topic in spec.cameras]
    odom_pub = node.create_publisher(Odometry, spec.odom_topic, qos_profile_sensor_data)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not all(
            p.get_subscription_count() for p in [*img_pubs, *info_pubs, odom_pub]):
        time.sleep(0.05)
    time.sleep(0.5)  # discovery completes on the subscriber side too: best effort drops what it sends earlier
    sent = {'images': 0, 'camera_info': 0, 'odometry': 0}
    events = sorted([(k / spec.rate_hz, 'frame', k) for k in range(int(spec.seconds * spec.rate_hz))]
                    + [(k / spec.odom_rate_hz, 'odom', k) for k in range(int(spec.seconds * spec.odom_rate_hz) + 1)])
    late = []
    t0 = time.monotonic()
    for t, kind, k in events:
        delay = t - (time.monotonic() - t0)
        if delay > 0:
            time.sleep(delay)
        late.append(max(0.0, -delay))
        stamp = node.get_clock().now().to_msg()
        if kind == 'odom':
            msg = Odometry()
            msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, 'odom', 'base_link'
            msg.twist.twist.linear.x = spec.speed_mps
            msg.twist.twist.angular.z = 0.1 * math.sin(0.5 * t)
            odom_pub.publish(msg)
            sent['odometry'] += 1
            continue
        for i, (name, _, _) in enumerate(spec.cameras):
            info = CameraInfo(width=spec.width, height=spec.height, distortion_model='plumb_bob')
            info.header.stamp, info.header.frame_id = stamp, f'cam_{name}'
            info.k = [f, 0.0, spec.width / 2, 0.0, f, spec.height / 2, 0.0, 0.0, 1.0]
            info.d = [0.0] * 5
            info_pubs[i].publish(info)
            img = CompressedImage(format='jpeg', data=jpegs[i][k % spec.distinct_frames])
            img.header = info.header
            img_pubs[i].publish(img)
            sent['images'] += 1
            sent['camera_info'] += 1
    sent['publisher_late_ms_p99'] = round(float(np.percentile(late, 99)) * 1e3, 2)
    time.sleep(0.5)  # best effort: a participant destroyed at once can take its last message with it
    node.destroy_node()
    rclpy.shutdown()
    return sent


def bench_load(config: str, overrides: list[str], spec_overrides: dict) -> dict:
    """Node in this process, publisher in a child process; returns the figures (also printed)."""
    import rclpy
    from rclpy.parameter import Parameter

    from ..config import load_config
    from ..ros.executor import spin_in_thread, stop_spinning
    from ..ros.node import CalibratorNode
    from .node import node_parameters

    cfg = load_config(config, overrides)
    spec = LoadSpec(cameras=[(c.name, c.image_topic, c.info_topic) for c in cfg.cameras],
                    odom_topic=cfg.odometry_topic, **spec_overrides)
    extra = ['node.after_convergence=refine', 'node.tf_wait_s=0.0']  # the synthetic stream has no /tf_static
    params = [Parameter(k, value=v) for k, v in node_parameters(config, overrides + extra)]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = CalibratorNode(context=ctx, parameter_overrides=params)
    spin, executor = spin_in_thread(node, ctx)  # the executor of `ros2 run sesc_ros calibrator`
    try:
        child = subprocess.Popen([sys.executable, '-m', 'sesc_ros.bench.load', json.dumps(asdict(spec))],
                                 stdout=subprocess.PIPE, text=True)
        peak_mb, steps_at, t_first = 0.0, None, None
        while child.poll() is None:
            time.sleep(0.1)
            peak_mb = max(peak_mb, node.buffer.nbytes / 1e6)
            if steps_at is None and node.trainer.global_step > 0:
                steps_at, t_first = node.trainer.global_step, time.monotonic()
        t_end, steps_end = time.monotonic(), node.trainer.global_step
        if child.returncode != 0:
            raise RuntimeError(f'load publisher failed with exit code {child.returncode}')
        sent = json.loads(child.stdout.read().strip().splitlines()[-1])
        time.sleep(0.5)
        stats = node.pipeline.stats.as_dict()
        lat = np.asarray(node.callback_seconds) * 1e3
        received = sum(stats['images'].values()) + stats['dropped'].get('no_camera_info', 0)
        training_s = (t_end - t_first) if t_first else 0.0
        result = {
            'cameras': len(spec.cameras), 'size': f'{spec.width}x{spec.height}', 'rate_hz': spec.rate_hz,
            'odom_rate_hz': spec.odom_rate_hz, 'seconds': spec.seconds,
            'model_size': f'{cfg.model.width}x{cfg.model.height}',
            'images_sent': sent['images'], 'images_lost': sent['images'] - received,
            'odometry_sent': sent['odometry'], 'odometry_lost': sent['odometry'] - stats['velocities'],
            'callback_ms_p50': round(float(np.percentile(lat, 50)), 2) if lat.size else None,
            'callback_ms_p99': round(float(np.percentile(lat, 99)), 2) if lat.size else None,
            'samples': stats['samples'], 'dropped': {k: v for k, v in stats['dropped'].items() if v},
            'buffer_ceiling_mb': cfg.ingest.max_buffer_mb, 'buffer_peak_mb': round(peak_mb, 1),
            'buffer_evicted': node.buffer.evicted,
            'trainer_steps_per_s': round((steps_end - steps_at) / training_s, 2) if training_s > 1 else 0.0,
            'trainer_step_s': round(node.trainer.snapshot().step_time_s, 3),
            'max_rss_mb': round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            'publisher_late_ms_p99': sent['publisher_late_ms_p99'], 'trainer_error': node.thread.error,
        }
        print(json.dumps(result, indent=2))
        return result
    finally:
        stop_spinning(node, executor, ctx, spin)


def main(argv: list[str] | None = None) -> int:
    """Child-process entry point: ``python -m sesc_ros.bench.load '<LoadSpec as JSON>'``."""
    parser = argparse.ArgumentParser(prog='sesc_ros.bench.load')
    parser.add_argument('spec')
    raw = json.loads(parser.parse_args(argv).spec)
    raw['cameras'] = [tuple(c) for c in raw['cameras']]
    print(json.dumps(publish(LoadSpec(**raw))))
    return 0


if __name__ == '__main__':
    sys.exit(main())
