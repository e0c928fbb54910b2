"""Building standard ROS 2 messages as rosbags objects for writing bags (simulator, converters)."""

from __future__ import annotations

import cv2
import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_typestore

from ..transforms import quaternion_from_matrix

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types
_ZERO = QosTime(0, 0)
_INF = QosTime(9223372036, 854775807)
LATCHED_QOS = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                  _INF, _INF, QosLiveliness.AUTOMATIC, _INF, False)
del _ZERO


def header(stamp_ns: int, frame_id: str):
    return T['std_msgs/msg/Header'](
        stamp=T['builtin_interfaces/msg/Time'](sec=int(stamp_ns // 1_000_000_000),
                                               nanosec=int(stamp_ns % 1_000_000_000)),
        frame_id=frame_id)


def stamp_ns(hdr) -> int:
    return int(hdr.stamp.sec) * 1_000_000_000 + int(hdr.stamp.nanosec)


def image_msg(rgb: np.ndarray, stamp: int, frame_id: str, encoding: str = 'rgb8'):
    """``rgb`` uint8 (H, W, 3) in RGB order, encoded as ``encoding`` (rgb8, bgr8, mono8, ...)."""
    if encoding == 'rgb8':
        data = rgb
    elif encoding == 'bgr8':
        data = rgb[..., ::-1]
    elif encoding == 'rgba8':
        data = np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 255, np.uint8)], 2)
    elif encoding == 'bgra8':
        data = np.concatenate([rgb[..., ::-1], np.full(rgb.shape[:2] + (1,), 255, np.uint8)], 2)
    elif encoding == 'mono8':
        data = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    elif encoding == 'mono16':
        data = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.uint16) * 257
    else:
        raise ValueError(f'image encoding {encoding!r} not supported for writing')
    data = np.ascontiguousarray(data)
    h, w = data.shape[:2]
    return T['sensor_msgs/msg/Image'](
        header=header(stamp, frame_id), height=h, width=w, encoding=encoding, is_bigendian=0,
        step=int(data.strides[0]), data=data.reshape(-1).view(np.uint8))


def compressed_image_msg(rgb: np.ndarray, stamp: int, frame_id: str, fmt: str = 'jpeg', quality: int = 92):
    ext = '.jpg' if fmt == 'jpeg' else '.png'
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if fmt == 'jpeg' else []
    ok, buf = cv2.imencode(ext, np.ascontiguousarray(rgb[..., ::-1]), params)
    if not ok:
        raise RuntimeError('image encoding failed')
    return T['sensor_msgs/msg/CompressedImage'](header=header(stamp, frame_id), format=fmt,
                                                data=buf.reshape(-1))


def camera_info_msg(K: np.ndarray, width: int, height: int, stamp: int, frame_id: str,
                    D: np.ndarray | None = None):
    P = np.zeros((3, 4))
    P[:3, :3] = K
    return T['sensor_msgs/msg/CameraInfo'](
        header=header(stamp, frame_id), height=height, width=width, distortion_model='plumb_bob',
        d=np.zeros(5) if D is None else np.asarray(D, float), k=np.asarray(K, float).reshape(-1),
        r=np.eye(3).reshape(-1), p=P.reshape(-1), binning_x=0, binning_y=0,
        roi=T['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def _vec3(v):
    return T['geometry_msgs/msg/Vector3'](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def transform_stamped(T_parent_child: np.ndarray, stamp: int, parent: str, child: str):
    q = quaternion_from_matrix(T_parent_child[:3, :3])
    return T['geometry_msgs/msg/TransformStamped'](
        header=header(stamp, parent), child_frame_id=child,
        transform=T['geometry_msgs/msg/Transform'](
            translation=_vec3(T_parent_child[:3, 3]),
            rotation=T['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2], w=q[3])))


def tf_message(transforms: list):
    return T['tf2_msgs/msg/TFMessage'](transforms=transforms)


def odometry_msg(stamp: int, T_odom_base: np.ndarray, v: tuple[float, float, float],
                 w: tuple[float, float, float], odom_frame: str = 'odom', base_frame: str = 'base_link'):
    """Pose in ``odom_frame``, twist in ``base_frame`` (REP-105)."""
    q = quaternion_from_matrix(T_odom_base[:3, :3])
    pose = T['geometry_msgs/msg/Pose'](
        position=T['geometry_msgs/msg/Point'](x=float(T_odom_base[0, 3]), y=float(T_odom_base[1, 3]),
                                              z=float(T_odom_base[2, 3])),
        orientation=T['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2], w=q[3]))
    twist = T['geometry_msgs/msg/Twist'](linear=_vec3(v), angular=_vec3(w))
    return T['nav_msgs/msg/Odometry'](
        header=header(stamp, odom_frame), child_frame_id=base_frame,
        pose=T['geometry_msgs/msg/PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
        twist=T['geometry_msgs/msg/TwistWithCovariance'](twist=twist, covariance=np.zeros(36)))


def twist_stamped_msg(stamp: int, v: tuple[float, float, float], w: tuple[float, float, float],
                      frame: str = 'base_link'):
    return T['geometry_msgs/msg/TwistStamped'](
        header=header(stamp, frame), twist=T['geometry_msgs/msg/Twist'](linear=_vec3(v), angular=_vec3(w)))
