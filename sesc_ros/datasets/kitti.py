"""`sesc convert kitti DRIVE_DIR OUT_BAG`: a KITTI raw drive (rectified colour pair image_02 /
image_03, calibration, OXTS) as a rosbag2 MCAP bag with standard topics plus ground truth."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import cv2
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from ..ingest import bag_messages as bm
from ..outputs.groundtruth import GroundTruth, GroundTruthCamera, write_ground_truth

CAMERAS = ('image_02', 'image_03')  # left / right rectified colour cameras; image_02 is the reference
BASE_FRAME = 'base_link'            # the OXTS (IMU/GPS) frame


def _read_calib(path: Path) -> dict[str, np.ndarray]:
    out = {}
    for line in path.read_text().splitlines():
        key, _, value = line.partition(':')
        try:
            out[key.strip()] = np.array([float(v) for v in value.split()])
        except ValueError:
            continue  # calib_time and other text fields
    return out


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R.reshape(3, 3), t.reshape(3)
    return T


def _stamps(path: Path, n: int) -> list[int]:
    out = []
    epoch = dt.datetime(1970, 1, 1)
    for line in path.read_text().splitlines()[:n]:
        day, _, clock = line.strip().partition(' ')
        whole, _, frac = clock.partition('.')
        t = dt.datetime.strptime(f'{day} {whole}', '%Y-%m-%d %H:%M:%S')
        out.append(int((t - epoch).total_seconds()) * 1_000_000_000 + int(frac.ljust(9, '0')[:9]))
    return out


def kitti_rig(date_dir: Path) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, tuple[int, int]]]:
    """Rectified intrinsics, ``T_{cam <- imu}`` and image size of image_02 / image_03."""
    cam = _read_calib(date_dir / 'calib_cam_to_cam.txt')
    velo = _read_calib(date_dir / 'calib_velo_to_cam.txt')
    imu = _read_calib(date_dir / 'calib_imu_to_velo.txt')
    T_cam0_velo = _rigid(velo['R'], velo['T'])
    T_velo_imu = _rigid(imu['R'], imu['T'])
    R_rect = np.eye(4)
    R_rect[:3, :3] = cam['R_rect_00'].reshape(3, 3)
    K, T_cam_imu, size = {}, {}, {}
    for c in CAMERAS:
        idx = c[-2:]
        P = cam[f'P_rect_{idx}'].reshape(3, 4)
        K[c] = P[:, :3].copy()
        offset = np.eye(4)
        offset[:3, 3] = np.linalg.solve(P[:, :3], P[:, 3])  # rectified cam i = rectified cam 0 + b_i
        T_cam_imu[c] = offset @ R_rect @ T_cam0_velo @ T_velo_imu
        w, h = cam[f'S_rect_{idx}']
        size[c] = (int(w), int(h))
    return K, T_cam_imu, size


def convert_kitti(drive_dir: str | Path, out: str | Path) -> Path:
    drive_dir, out = Path(drive_dir), Path(out)
    date_dir = drive_dir.parent
    if not (date_dir / 'calib_cam_to_cam.txt').exists():
        raise FileNotFoundError(f'kitti: {date_dir}/calib_cam_to_cam.txt not found (DRIVE_DIR must be '
                                '<date>/<date>_drive_XXXX_sync inside the KITTI raw layout)')
    K, T_cam_imu, size = kitti_rig(date_dir)
    images = {c: sorted((drive_dir / c / 'data').glob('*.png')) for c in CAMERAS}
    n = min(len(v) for v in images.values())
    oxts_files = sorted((drive_dir / 'oxts' / 'data').glob('*.txt'))
    if n == 0 or not oxts_files:
        raise FileNotFoundError(f'kitti: no images or OXTS data under {drive_dir}')
    stamps = {c: _stamps(drive_dir / c / 'timestamps.txt', n) for c in CAMERAS}
    oxts_stamps = _stamps(drive_dir / 'oxts' / 'timestamps.txt', len(oxts_files))
    if out.exists():
        raise FileExistsError(f'out: {out} exists')
    ts = bm.TYPESTORE
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c: (writer.add_connection(f'/kitti/{c}/image_raw', 'sensor_msgs/msg/Image', typestore=ts),
                     writer.add_connection(f'/kitti/{c}/camera_info', 'sensor_msgs/msg/CameraInfo', typestore=ts))
                 for c in CAMERAS}
        odom = writer.add_connection('/odom', 'nav_msgs/msg/Odometry', typestore=ts)
        tf = writer.add_connection('/tf_static', 'tf2_msgs/msg/TFMessage', typestore=ts,
                                   offered_qos_profiles=[bm.LATCHED_QOS])
        t0 = min(min(s) for s in stamps.values())
        tfs = [bm.transform_stamped(np.linalg.inv(T_cam_imu[c]), t0, BASE_FRAME, f'cam_{c}') for c in CAMERAS]
        writer.write(tf, t0, ts.serialize_cdr(bm.tf_message(tfs), 'tf2_msgs/msg/TFMessage'))
        for f, stamp in zip(oxts_files, oxts_stamps, strict=True):
            v = np.array(f.read_text().split(), float)
            # OXTS velocities and angular rates in the IMU frame (x forward, y left, z up = base_link)
            msg = bm.odometry_msg(stamp, np.eye(4), tuple(v[8:11]), tuple(v[20:23]))
            writer.write(odom, stamp, ts.serialize_cdr(msg, 'nav_msgs/msg/Odometry'))
        for i in range(n):
            for c in CAMERAS:
                stamp = stamps[c][i]
                w, h = size[c]
                info = bm.camera_info_msg(K[c], w, h, stamp, f'cam_{c}')
                writer.write(conns[c][1], stamp, ts.serialize_cdr(info, 'sensor_msgs/msg/CameraInfo'))
                bgr = cv2.imread(str(images[c][i]), cv2.IMREAD_COLOR)
                if bgr is None or bgr.shape[:2] != (h, w):
                    raise ValueError(f'kitti: {images[c][i]} unreadable or not {w}x{h}')
                msg = bm.image_msg(np.ascontiguousarray(bgr[..., ::-1]), stamp, f'cam_{c}')
                writer.write(conns[c][0], stamp, ts.serialize_cdr(msg, 'sensor_msgs/msg/Image'))
    T_ref_imu = T_cam_imu[CAMERAS[0]]
    gt = GroundTruth(CAMERAS[0], tuple(
        GroundTruthCamera(c, f'cam_{c}', T_cam_imu[c] @ np.linalg.inv(T_ref_imu), np.linalg.inv(T_cam_imu[c]), K[c],
                          *size[c]) for c in CAMERAS))
    write_ground_truth(out / 'ground_truth.yaml', gt, {'base_frame': BASE_FRAME, 'source': str(drive_dir),
                                                       'odometry_topic': '/odom'})
    return out
