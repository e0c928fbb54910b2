"""The node's /diagnostics built from a trainer snapshot (ros/diagnostics.py), without DDS: the final
per-axis uncertainty shows per camera, an uncertain verdict is a WARN that names the camera and
axis, and a determined one is OK."""

import time
from types import SimpleNamespace

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus

from sesc_ros.config import config_from_dict
from sesc_ros.method.convergence import convergence_verdict
from sesc_ros.method.snapshot import Quality, Snapshot
from sesc_ros.ros.diagnostics import trainer_diagnostics


class _Buffer(list):
    """The node's sample buffer: its length and how many it evicted."""

    evicted = 0


def _node(names: list[str]) -> SimpleNamespace:
    now = time.monotonic()
    stats = {'images': dict.fromkeys(names, 30), 'rig_frames': 30, 'samples': 28, 'dropped': {}}
    return SimpleNamespace(
        get_name=lambda: 'calibrator', cfg=config_from_dict({}), names=names, reference=names[0],
        pipeline=SimpleNamespace(stats=SimpleNamespace(as_dict=lambda: stats)),
        buffer=_Buffer(),
        trainer=SimpleNamespace(guard=SimpleNamespace(faults=SimpleNamespace(counts={}, in_a_row=0, last=''))),
        thread=SimpleNamespace(error=None), last_image=dict.fromkeys(names, now), last_velocity=(10.0, now),
        frame={n: f'{n}_optical' for n in names}, rig_prior=SimpleNamespace(sources=dict.fromkeys(names, 'tf')),
        preparers=dict.fromkeys(names))


def _snapshot(q: Quality, names: list[str]) -> Snapshot:
    return Snapshot('polish', 4, 100, 2000, True, {n: np.eye(4) for n in names}, {'total': 0.1}, q)


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_final_uncertainty_shows_per_camera_and_an_uncertain_axis_warns():
    names = ['left', 'right']
    q = Quality(mean_speed=10.0, turning_fraction=0.5, rot_change_deg={'right': 0.0}, trans_change_m={'right': 0.0})
    q.final_uncertainty = {'right': {'rotation_std_deg': {'pitch': 0.01, 'yaw': 0.02, 'roll': 0.03},
                                     'position_std_m': {'x': 0.002, 'y': 0.003, 'z': 0.25}}}
    q.converged, q.reason = convergence_verdict(q, 100, True, 'polish', 1.0, set(names), (1.0, 0.1))
    trainer, _, right = trainer_diagnostics(_node(names), _snapshot(q, names)).status
    assert trainer.level == DiagnosticStatus.WARN and 'uncertain: right z' in trainer.message, trainer.message
    values = _values(right)
    assert values['final_rotation_std_deg'] == 'pitch=0.010 yaw=0.020 roll=0.030'
    assert values['final_position_std_m'] == 'x=0.0020 y=0.0030 z=0.2500'
    # every axis within its bound: converged, OK
    q.final_uncertainty['right']['position_std_m']['z'] = 0.004
    q.converged, q.reason = convergence_verdict(q, 100, True, 'polish', 1.0, set(names), (1.0, 0.1))
    trainer, _, _ = trainer_diagnostics(_node(names), _snapshot(q, names)).status
    assert q.converged and trainer.level == DiagnosticStatus.OK, trainer.message
