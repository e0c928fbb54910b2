"""Ground-truth files: true extrinsics (direction stated in words), intrinsics, trajectory.

Format ``sesc_ground_truth/1`` (YAML)::

    reference: front                  # the reference camera (E_ref = identity)
    cameras:
      - name: front_left
        frame_id: cam_front_left
        T_cam_from_ref: 4x4 rows      # E_i: maps points from the reference optical frame into camera i
        pose_in_ref: {xyz, quaternion_xyzw}   # inverse of E_i: pose of camera i in the reference frame
        T_base_cam: 4x4 rows          # pose of camera i's optical frame in base_link
        width, height, K (3x3 rows)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..transforms import quaternion_from_matrix
from .atomic import write_text_atomic
from .errors import OutputError

FORMAT = 'sesc_ground_truth/1'
DIRECTION = ('T_cam_from_ref (E_i) maps points from the reference camera optical frame into camera i; '
             'pose_in_ref is its inverse: the pose of camera i in the reference camera optical frame '
             '(ROS: header.frame_id = reference frame, child_frame_id = camera frame).')


@dataclass(frozen=True)
class GroundTruthCamera:
    name: str
    frame_id: str
    T_cam_from_ref: np.ndarray
    T_base_cam: np.ndarray | None
    K: np.ndarray | None
    width: int
    height: int


@dataclass(frozen=True)
class GroundTruth:
    reference: str
    cameras: tuple[GroundTruthCamera, ...]

    def extrinsics(self) -> dict[str, np.ndarray]:
        return {c.name: c.T_cam_from_ref for c in self.cameras}

    def camera(self, name: str) -> GroundTruthCamera:
        for c in self.cameras:
            if c.name == name or c.frame_id == name:
                return c
        raise KeyError(name)


def _rows(a: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(a)]


def write_ground_truth(path: Path, gt: GroundTruth, extra: dict | None = None) -> None:
    cams = []
    for c in gt.cameras:
        pose = np.linalg.inv(c.T_cam_from_ref)
        entry = {
            'name': c.name, 'frame_id': c.frame_id, 'width': c.width, 'height': c.height,
            'T_cam_from_ref': _rows(c.T_cam_from_ref),
            'pose_in_ref': {'xyz': [float(v) for v in pose[:3, 3]],
                            'quaternion_xyzw': [float(v) for v in quaternion_from_matrix(pose[:3, :3])]},
        }
        if c.T_base_cam is not None:
            entry['T_base_cam'] = _rows(c.T_base_cam)
        if c.K is not None:
            entry['K'] = _rows(c.K)
        cams.append(entry)
    doc = {'format': FORMAT, 'direction': DIRECTION, 'reference': gt.reference, 'cameras': cams}
    doc.update(extra or {})
    write_text_atomic(path, yaml.safe_dump(doc, sort_keys=False, width=120, default_flow_style=None))


def read_ground_truth(path: Path) -> GroundTruth:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f'ground truth: {path} does not exist')
    doc = yaml.safe_load(path.read_text()) or {}
    if doc.get('format') != FORMAT:
        raise OutputError(f'ground truth {path}: format must be {FORMAT!r}, got {doc.get("format")!r}')
    cams = []
    for c in doc['cameras']:
        cams.append(GroundTruthCamera(
            c['name'], c.get('frame_id', c['name']), np.asarray(c['T_cam_from_ref'], float),
            np.asarray(c['T_base_cam'], float) if 'T_base_cam' in c else None,
            np.asarray(c['K'], float) if 'K' in c else None, int(c.get('width', 0)), int(c.get('height', 0))))
    return GroundTruth(str(doc['reference']), tuple(cams))
