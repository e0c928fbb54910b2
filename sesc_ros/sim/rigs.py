"""Camera rigs for the simulator: presets (``ddad6``, ``stereo``) and rigs from YAML.

A camera's mounting is its optical frame's pose in ``base_link`` (x forward, y left, z up):
position plus yaw (left positive), pitch (down positive) and roll of the camera body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

# Columns: the optical axes (x right, y down, z forward) expressed in a forward-looking body frame.
BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class RigError(ValueError):
    """A rig description that cannot be used; the message names the field."""


@dataclass(frozen=True)
class SimCamera:
    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    T_base_cam: np.ndarray  # pose of the camera optical frame in base_link (4x4)

    @property
    def frame_id(self) -> str:
        return f'cam_{self.name}'

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def facing_backward(self) -> bool:
        """Optical axis points backwards in base_link (needs the (pi, 0, pi) start)."""
        return bool(self.T_base_cam[0, 2] < 0.0)

    def scaled(self, width: int, height: int) -> SimCamera:
        sx, sy = width / self.width, height / self.height
        return SimCamera(self.name, width, height, self.fx * sx, self.fy * sy,
                         (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5, self.T_base_cam)


@dataclass(frozen=True)
class SimRig:
    name: str
    cameras: tuple[SimCamera, ...]
    reference: str = field(default='')

    def __post_init__(self) -> None:
        if not self.cameras:
            raise RigError('rig.cameras: a rig needs at least one camera')
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise RigError(f'rig.cameras: duplicate camera names in {names}')
        if not self.reference:
            object.__setattr__(self, 'reference', names[0])
        if self.reference not in names:
            raise RigError(f'rig.reference: {self.reference!r} is not one of {names}')

    @property
    def ref_camera(self) -> SimCamera:
        return next(c for c in self.cameras if c.name == self.reference)

    def extrinsics(self) -> dict[str, np.ndarray]:
        """``E_i = T_{cam_i <- ref}`` for every camera (identity for the reference)."""
        T_base_ref = self.ref_camera.T_base_cam
        return {c.name: np.linalg.inv(c.T_base_cam) @ T_base_ref for c in self.cameras}


def mount_matrix(x: float, y: float, z: float, yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Optical-frame pose in base_link from position and body yaw/pitch(down)/roll (radians)."""
    cy_, sy_ = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    Rz = np.array([[cy_, -sy_, 0], [sy_, cy_, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])  # positive pitch tilts the x axis down
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Ry @ Rx @ BODY_FROM_OPTICAL
    T[:3, 3] = (x, y, z)
    return T


def _camera(name: str, width: int, height: int, hfov_deg: float, pos: tuple[float, float, float],
            yaw_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> SimCamera:
    fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    T = mount_matrix(*pos, math.radians(yaw_deg), math.radians(pitch_deg), math.radians(roll_deg))
    return SimCamera(name, width, height, fx, fx, (width - 1) / 2.0, (height - 1) / 2.0, T)


def ddad6(width: int = 160, height: int = 96) -> SimRig:
    """Six cameras around a car as in DDAD; neighbours overlap by roughly 10-30 %."""
    cams = (
        _camera('front', width, height, 70.0, (1.60, 0.00, 1.55), 0.0, 1.0, 0.3),
        _camera('front_left', width, height, 95.0, (1.20, 0.85, 1.50), 62.0, 2.0, -0.8),
        _camera('front_right', width, height, 95.0, (1.20, -0.85, 1.50), -61.0, 1.5, 0.6),
        _camera('back_left', width, height, 95.0, (-0.90, 0.80, 1.45), 128.0, 2.5, 0.5),
        _camera('back_right', width, height, 95.0, (-0.90, -0.80, 1.45), -127.0, 2.0, -0.4),
        _camera('back', width, height, 70.0, (-1.30, 0.05, 1.60), 180.0, 3.0, 0.7),
    )
    return SimRig('ddad6', cams)


def stereo(width: int = 192, height: int = 64) -> SimRig:
    """KITTI-like forward stereo pair: 0.54 m baseline, left camera is the reference."""
    cams = (
        _camera('left', width, height, 82.0, (0.27, 0.27, 1.65), 0.0, 0.0, 0.0),
        _camera('right', width, height, 82.0, (0.27, -0.27, 1.65), 0.0, 0.0, 0.0),
    )
    return SimRig('stereo', cams)


PRESETS = {'ddad6': ddad6, 'stereo': stereo}


def preset(name: str, width: int | None = None, height: int | None = None) -> SimRig:
    if name not in PRESETS:
        raise RigError(f'preset: unknown rig preset {name!r} (known: {", ".join(sorted(PRESETS))})')
    kwargs = {k: v for k, v in (('width', width), ('height', height)) if v is not None}
    return PRESETS[name](**kwargs)


def _check_rotation(R: np.ndarray, where: str) -> None:
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise RigError(f'{where}: rotation must be a finite 3x3 matrix')
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise RigError(f'{where}: rotation is not orthonormal with det +1')


def rig_from_dict(data: dict, name: str = 'custom') -> SimRig:
    """Rig from a YAML mapping. Each camera gives ``name``, ``width``, ``height``, intrinsics
    (``fx``, ``fy``, ``cx``, ``cy``, or ``hfov_deg``) and its pose in base_link, either as
    ``mount: {x, y, z, yaw_deg, pitch_deg, roll_deg}`` or ``T_base_cam`` (4x4 rows)."""
    cams_data = data.get('cameras')
    if not isinstance(cams_data, list) or not cams_data:
        raise RigError('rig.cameras: a rig needs at least one camera')
    cams = []
    for i, c in enumerate(cams_data):
        where = f'rig.cameras[{i}]'
        try:
            cname, width, height = str(c['name']), int(c['width']), int(c['height'])
        except KeyError as exc:
            raise RigError(f'{where}.{exc.args[0]}: missing') from None
        if width <= 0 or height <= 0:
            raise RigError(f'{where}.width/height: must be positive')
        if 'T_base_cam' in c:
            T = np.asarray(c['T_base_cam'], dtype=float)
            if T.shape != (4, 4):
                raise RigError(f'{where}.T_base_cam: must be 4x4')
            _check_rotation(T[:3, :3], f'{where}.T_base_cam')
        elif 'mount' in c:
            m = c['mount']
            T = mount_matrix(float(m.get('x', 0)), float(m.get('y', 0)), float(m.get('z', 0)),
                             math.radians(float(m.get('yaw_deg', 0))), math.radians(float(m.get('pitch_deg', 0))),
                             math.radians(float(m.get('roll_deg', 0))))
        else:
            raise RigError(f'{where}.mount: give mount or T_base_cam')
        if 'hfov_deg' in c:
            fov = float(c['hfov_deg'])
            if not 1.0 < fov < 179.0:
                raise RigError(f'{where}.hfov_deg: must be in (1, 179)')
            fx = fy = (width / 2.0) / math.tan(math.radians(fov) / 2.0)
        else:
            fx, fy = float(c.get('fx', 0)), float(c.get('fy', c.get('fx', 0)))
            if fx <= 0 or fy <= 0:
                raise RigError(f'{where}.fx: give positive fx/fy or hfov_deg')
        cx, cy = float(c.get('cx', (width - 1) / 2)), float(c.get('cy', (height - 1) / 2))
        cams.append(SimCamera(cname, width, height, fx, fy, cx, cy, T))
    return SimRig(str(data.get('name', name)), tuple(cams), str(data.get('reference', '')))


def load_rig(spec: str, width: int | None = None, height: int | None = None) -> SimRig:
    """A preset name or a path to a rig YAML file."""
    path = Path(spec)
    if path.suffix in ('.yaml', '.yml'):
        if not path.exists():
            raise RigError(f'rig: file {spec} does not exist')
        rig = rig_from_dict(yaml.safe_load(path.read_text()) or {}, path.stem)
        if width and height:
            rig = SimRig(rig.name, tuple(c.scaled(width, height) for c in rig.cameras), rig.reference)
        return rig
    return preset(spec, width, height)
