"""Helpers that write small hand-made bags (for ingest error cases)."""

from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from sesc_ros.ingest import bag_messages as bm

START = 1_700_000_000 * 10**9


def write_bag(path: Path, messages: list[tuple[str, str, int, object]], storage=StoragePlugin.MCAP) -> Path:
    """messages: (topic, msgtype, log time ns, message object)."""
    conns = {}
    with Writer(path, version=9, storage_plugin=storage) as w:
        for topic, msgtype, t, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=bm.TYPESTORE)
            w.write(conns[topic], t, bm.TYPESTORE.serialize_cdr(msg, msgtype))
    return path


def drive_messages(n_frames=8, cams=('a', 'b'), size=(64, 64), speed=lambda i: 8.0, period_ns=100_000_000,
                   image_size=None, stamp=lambda i, c: START + i * 100_000_000, info_size=None):
    """A synthetic drive: per camera Image + CameraInfo per frame and 50 Hz odometry."""
    rng = np.random.default_rng(0)
    w, h = size
    K = np.array([[50.0, 0, (w - 1) / 2], [0, 50.0, (h - 1) / 2], [0, 0, 1]])
    msgs = []
    for i in range(n_frames):
        for c in cams:
            t = stamp(i, c)
            iw, ih = info_size or size
            msgs.append((f'/{c}/camera_info', 'sensor_msgs/msg/CameraInfo', t,
                         bm.camera_info_msg(K, iw, ih, t, f'cam_{c}')))
            iw, ih = image_size or size
            img = rng.integers(0, 255, (ih, iw, 3), dtype=np.uint8)
            msgs.append((f'/{c}/image_raw', 'sensor_msgs/msg/Image', t, bm.image_msg(img, t, f'cam_{c}')))
    for j in range(int(n_frames * period_ns / 20_000_000) + 10):
        t = START - 100_000_000 + j * 20_000_000
        v = speed(j * 20_000_000 / period_ns)
        msgs.append(('/odom', 'nav_msgs/msg/Odometry', t, bm.odometry_msg(t, np.eye(4), (v, 0, 0), (0, 0, 0.1))))
    msgs.sort(key=lambda m: m[2])
    return msgs


def write_mcap(path: Path, messages: list[tuple[str, str, int, object]], chunk_size: int = 16_000,
               compression: str = 'zstd', crcs: bool = True, chunked: bool = True) -> Path:
    """A bare .mcap written with the mcap library (as ros2 bag record's writer does: chunks with
    CRCs, compressed), for damage cases that rosbags' own writer does not produce."""
    from mcap.writer import CompressionType, Writer

    comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, '': CompressionType.NONE}[compression]
    with open(path, 'wb') as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=comp, enable_crcs=crcs, use_chunking=chunked)
        w.start(profile='ros2', library='sesc_ros tests')
        channels = {}
        for topic, msgtype, t, msg in messages:
            if topic not in channels:
                text = bm.TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0]
                sid = w.register_schema(msgtype, 'ros2msg', text.encode())
                channels[topic] = w.register_channel(topic, 'cdr', sid)
            w.add_message(channels[topic], t, bytes(bm.TYPESTORE.serialize_cdr(msg, msgtype)), t)
        w.finish()
    return path
