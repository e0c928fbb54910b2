"""Decoding of standard ROS messages (rosbags or rclpy objects alike) into numpy data."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import DecodeError


def stamp_ns(msg) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


_CHANNELS = {'rgb8': 3, 'bgr8': 3, 'rgba8': 4, 'bgra8': 4, 'mono8': 1, 'mono16': 1, '8UC1': 1, '8UC3': 3,
             '16UC1': 1}


def decode_image(msg) -> np.ndarray:
    """sensor_msgs/Image -> (H, W, 3) uint8 RGB."""
    enc = msg.encoding
    if enc not in _CHANNELS:
        raise DecodeError(f'image encoding {enc!r} not supported (supported: {", ".join(_CHANNELS)})')
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    wide = enc in ('mono16', '16UC1')
    ch = _CHANNELS[enc]
    row_bytes = w * ch * (2 if wide else 1)
    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data, np.uint8)
    if h <= 0 or w <= 0 or step < row_bytes or data.size < step * (h - 1) + row_bytes:
        raise DecodeError(f'image data size {data.size} does not match {w}x{h} {enc} (step {step})')
    rows = np.lib.stride_tricks.as_strided(data, (h, row_bytes), (step, 1))
    if wide:
        dtype = '>u2' if msg.is_bigendian else '<u2'
        img16 = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
        gray = (img16 >> 8).astype(np.uint8)
        return np.repeat(gray[..., None], 3, axis=2)
    img = np.ascontiguousarray(rows).reshape(h, w, ch)
    if ch == 1:
        return np.repeat(img, 3, axis=2)
    if enc.startswith('bgr'):
        img = img[..., 2::-1]
    return np.ascontiguousarray(img[..., :3])


_REDUCED_READ = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
                 8: cv2.IMREAD_REDUCED_COLOR_8}


def decode_compressed_bgr(msg, reduce: int = 1) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg, png) -> (H/reduce, W/reduce, 3) uint8 BGR.

    ``reduce`` > 1 lets libjpeg decode straight to a smaller size (DCT scaling), several times
    faster than a full decode followed by a resize.
    """
    data = msg.data
    buf = data if isinstance(data, np.ndarray) else np.frombuffer(bytes(data), np.uint8)
    buf = buf.astype(np.uint8, copy=False).reshape(-1)
    img = cv2.imdecode(buf, _REDUCED_READ[reduce]) if buf.size else None
    if img is None:
        raise DecodeError(f'compressed image ({msg.format or "unknown format"}) could not be decoded')
    return img


def decode_compressed(msg) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg, png) -> (H, W, 3) uint8 RGB."""
    return cv2.cvtColor(decode_compressed_bgr(msg), cv2.COLOR_BGR2RGB)


@dataclass(frozen=True)
class Intrinsics:
    K: np.ndarray
    D: np.ndarray
    width: int
    height: int
    model: str

    @property
    def distorted(self) -> bool:
        return bool(np.any(np.abs(self.D) > 1e-12))


def decode_camera_info(msg) -> Intrinsics:
    """ROS 2 names the fields k / d, ROS 1 K / D."""
    K = np.asarray(msg.k if hasattr(msg, 'k') else msg.K, float).reshape(3, 3)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DecodeError(f'camera_info K is not a valid camera matrix: {K.reshape(-1).tolist()}')
    D = np.asarray(msg.d if hasattr(msg, 'd') else msg.D, float).reshape(-1)
    if msg.distortion_model not in ('', 'plumb_bob', 'rational_polynomial') and np.any(D):
        raise DecodeError(f'distortion model {msg.distortion_model!r} not supported')
    return Intrinsics(K, D, int(msg.width), int(msg.height), msg.distortion_model)


def _scale_K(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """K for an image resized by (sx, sy), pixel centres kept aligned."""
    return np.array([[K[0, 0] * sx, 0.0, (K[0, 2] + 0.5) * sx - 0.5],
                     [0.0, K[1, 1] * sy, (K[1, 2] + 0.5) * sy - 0.5], [0.0, 0.0, 1.0]])


def hires_within(requested: int, source_w: int, source_h: int, width: int, height: int) -> int:
    """The largest of 4 / 2 / 1, at most ``requested``, whose multiple of the training size (width,
    height) a camera's own (source_w, source_h) images cover: above them a second resolution would only
    be upsampled, 4-16x the pixels for nothing the images hold."""
    return max(f for f in (1, 2, 4) if f <= max(requested, 1) and (f == 1 or (
        source_w >= f * width and source_h >= f * height)))


class ImagePreparer:
    """Undistort (when D is non-zero) and resize to the training resolution, scaling K to match.

    Compressed messages are decoded at the largest power-of-two reduction that still covers the
    training size (a 640x384 JPEG for 160x96 training decodes at 1/4), with the undistortion
    maps built at that size; the result matches a full decode to within JPEG rounding.
    """

    def __init__(self, intr: Intrinsics, width: int, height: int, hires: int = 1) -> None:
        """``hires`` > 1: images come out at that multiple of (width, height), for a stage that
        refines above the training resolution (the pipeline makes the training-size copy), or at the
        largest multiple the camera's own images hold (``self.hires``, 1: the training resolution
        alone); ``K`` stays the training resolution's."""
        self.intr, self.hires = intr, hires_within(hires, intr.width, intr.height, width, height)
        hires = self.hires
        self.K = _scale_K(intr.K, width / intr.width, height / intr.height)
        width, height = width * hires, height * hires
        self.width, self.height = width, height
        self.reduce = max((r for r in (2, 4, 8) if intr.width % r == 0 and intr.height % r == 0
                           and intr.width // r >= width and intr.height // r >= height), default=1)
        self._maps = self._maps_reduced = None
        if intr.distorted:
            size = (intr.width, intr.height)
            self._maps = cv2.initUndistortRectifyMap(intr.K, intr.D, None, intr.K, size, cv2.CV_32FC1)
            self._maps_reduced = self._maps
            if self.reduce > 1:
                K_r = _scale_K(intr.K, 1 / self.reduce, 1 / self.reduce)
                self._maps_reduced = cv2.initUndistortRectifyMap(
                    K_r, intr.D, None, K_r, (intr.width // self.reduce, intr.height // self.reduce), cv2.CV_32FC1)

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """A full-resolution (H, W, 3) image -> training resolution (times ``hires``)."""
        h, w = rgb.shape[:2]
        if (w, h) != (self.intr.width, self.intr.height):
            raise DecodeError(f'image is {w}x{h} but its camera_info says {self.intr.width}x{self.intr.height}',
                              reason='size_mismatch')
        return self._finish(rgb, self._maps)

    def from_message(self, msg, compressed: bool) -> np.ndarray:
        """An Image / CompressedImage message -> (height, width, 3) uint8 RGB at training resolution
        (times ``hires``)."""
        if not compressed:
            return self(decode_image(msg))
        bgr = decode_compressed_bgr(msg, self.reduce)
        h, w = bgr.shape[:2]
        if (w, h) != (self.intr.width // self.reduce, self.intr.height // self.reduce):
            raise DecodeError(f'image is about {w * self.reduce}x{h * self.reduce} but its camera_info says '
                              f'{self.intr.width}x{self.intr.height}', reason='size_mismatch')
        return cv2.cvtColor(self._finish(bgr, self._maps_reduced), cv2.COLOR_BGR2RGB)

    def _finish(self, img: np.ndarray, maps) -> np.ndarray:
        if maps is not None:
            img = cv2.remap(img, *maps, cv2.INTER_LINEAR)
        if img.shape[:2] != (self.height, self.width):
            img = cv2.resize(img, (self.width, self.height), interpolation=cv2.INTER_AREA)
        return img


MAX_SPEED = 150.0  # m/s; faster odometry is a corrupt or unit-confused message, not a vehicle
MAX_RATE = 20.0    # rad/s


def decode_velocity(msg, msgtype: str) -> tuple[float, float, tuple[float, float]]:
    """Odometry (twist in child frame) or TwistStamped -> (forward speed m/s, yaw rate rad/s,
    (roll rate, pitch rate) rad/s; zeros from sources that give only the yaw rate)."""
    twist = msg.twist.twist if msgtype.endswith('Odometry') else msg.twist
    lin = np.array([twist.linear.x, twist.linear.y, twist.linear.z], float)
    with np.errstate(over='ignore', invalid='ignore'):  # a corrupt message: inf, refused below
        v = float(np.linalg.norm(lin)) * (-1.0 if lin[0] < 0 else 1.0)
    w = float(twist.angular.z)
    tilt = (float(twist.angular.x), float(twist.angular.y))
    if not (np.isfinite(v) and np.isfinite(w) and np.isfinite(tilt).all()):
        raise DecodeError(f'non-finite velocity ({v}, {w}, {tilt})', reason='bad_velocity')
    if abs(v) > MAX_SPEED or max(abs(w), *map(abs, tilt)) > MAX_RATE:
        raise DecodeError(f'implausible velocity ({v} m/s, {w} rad/s)', reason='bad_velocity')
    return v, w, tilt


def odometry_frame(msg) -> str:
    """The frame an odometry message's twist is given in (Odometry: its child frame; TwistStamped:
    its header frame); '' when it names none."""
    if msg is None:
        return ''
    return getattr(msg, 'child_frame_id', '') or getattr(getattr(msg, 'header', None), 'frame_id', '')
