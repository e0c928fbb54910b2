"""/diagnostics of the calibrator node: the trainer's stage, losses, excitation, inputs; one status per camera."""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..method.convergence import WARN_REASONS
from ..transforms import rpy_from_matrix


def _status(node, level, task: str, message: str, values: dict) -> DiagnosticStatus:
    return DiagnosticStatus(level=level, name=f'{node.get_name()}: {task}', message=message,
                            hardware_id='sesc_ros',
                            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def waiting_diagnostics(node) -> DiagnosticArray:
    """Before the rig's start is known: what the node waits for, and how long it still waits."""
    left = max(0.0, node.cfg.node.tf_wait_s - (time.monotonic() - node._started_at))
    values = {'tf_frames_known': len(node.tf_edges), 'odometry_frame': node.odom_frame or '(none yet)',
              'seconds_left': f'{left:.1f}', **{f'waiting.{k}': v for k, v in node.awaiting.items()}}
    level = DiagnosticStatus.OK
    if node.start_error:
        level, msg = DiagnosticStatus.ERROR, f'the trainer did not start: {node.start_error}'
    elif node.pipeline is not None:
        msg = 'building the networks; samples are buffered'
    else:
        msg = (f'waiting for {node.cfg.tf_topic} to mount every camera ({left:.1f} s left, then the default '
               f'start); inputs are not used until then')
    return DiagnosticArray(status=[_status(node, level, 'trainer', msg, values)])


def trainer_diagnostics(node, snap) -> DiagnosticArray:
    """One status for the trainer and one per camera (the array's header stamp is the caller's)."""
    if snap is None:
        return waiting_diagnostics(node)
    now = time.monotonic()
    stale_s = node.cfg.node.stale_after_s
    stats = node.pipeline.stats.as_dict()
    q = snap.quality
    values = {'stage': snap.stage, 'step': snap.global_step, 'samples_buffered': len(node.buffer),
              'samples_evicted': node.buffer.evicted, 'frames_received': sum(stats['images'].values()),
              'rig_frames': stats['rig_frames'], 'samples_used': stats['samples'],
              'loss': f'{snap.losses.get("total", float("nan")):.5f}',
              'rotation_change_deg': f'{max(q.rot_change_deg.values(), default=0.0):.4f}',
              'translation_change_m': f'{max(q.trans_change_m.values(), default=0.0):.5f}',
              'mean_speed_mps': f'{q.mean_speed:.2f}', 'turning_fraction': f'{q.turning_fraction:.2f}',
              'converged': q.converged, 'step_time_s': f'{snap.step_time_s:.3f}'}
    kept = [n for n, v in q.rotation_fit.items() if v['kept_start']]
    if kept:  # stage 2 found the ego-motion of these cameras inconsistent with any rigid rig
        values['stage2_kept_start'] = ' '.join(kept)
    values.update({f'dropped.{k}': v for k, v in stats['dropped'].items() if v})
    faults = node.trainer.guard.faults
    values.update({f'bad_steps.{k}': v for k, v in faults.counts.items()})
    inputs_stale = (not node.last_image or now - max(node.last_image.values()) > stale_s)
    speed = node.last_velocity[0] if node.last_velocity else 0.0
    values['speed_mps'] = f'{speed:.2f}'
    if node.thread.error:
        level, msg = DiagnosticStatus.ERROR, f'trainer failed: {node.thread.error}'
    elif faults.in_a_row:
        level, msg = DiagnosticStatus.WARN, f'undid a bad training step ({faults.last}); retrying at half the rate'
    elif inputs_stale:
        level, msg = DiagnosticStatus.STALE, f'no camera images for {stale_s:.1f} s'
    elif not node.last_velocity or now - node.last_velocity[1] > stale_s:
        level, msg = DiagnosticStatus.WARN, (f'no odometry for {stale_s:.1f} s on {node.cfg.odometry_topic}: '
                                             f'no metric scale, frames wait and are not trained on')
    elif abs(speed) < node.cfg.ingest.min_speed:
        level, msg = DiagnosticStatus.WARN, (f'vehicle stopped ({speed:.2f} m/s < ingest.min_speed): '
                                             f'no supervision, samples gated')
    elif snap.global_step > 0 and not q.converged and q.reason.startswith(WARN_REASONS):
        level, msg = DiagnosticStatus.WARN, q.reason
    else:
        level, msg = DiagnosticStatus.OK, q.reason
    statuses = [_status(node, level, 'trainer', msg, values)]
    for name in node.names:
        age = now - node.last_image[name] if name in node.last_image else float('inf')
        pose = np.linalg.inv(snap.extrinsics[name])
        cam_values = {'images': stats['images'].get(name, 0), 'last_image_age_s': f'{age:.2f}',
                      'frame_id': node.frame[name], 'parent_frame_id': node.frame[node.reference],
                      'prior_source': node.rig_prior.sources.get(name, ''),
                      'xyz_m': ' '.join(f'{v:.4f}' for v in pose[:3, 3]),
                      'rpy_deg': ' '.join(f'{np.degrees(v):.3f}' for v in rpy_from_matrix(pose[:3, :3])),
                      'rotation_spread_deg': f'{q.rot_spread_deg.get(name, 0.0):.4f}',
                      'translation_spread_m': f'{q.trans_spread_m.get(name, 0.0):.5f}'}
        fit = q.rotation_fit.get(name, {})
        if 'rotation_std_floor_deg' in fit:  # after stage 2: what its ego-motion could determine, 1 sigma
            floor = fit['rotation_std_floor_deg']
            cam_values['rotation_std_floor_deg'] = ' '.join(f'{a}={v:.3f}' for a, v in floor.items())
            if 'rotation_std_deg' in fit:  # with the start's uncertainty (the MAP update's posterior)
                cam_values['rotation_std_deg'] = ' '.join(f'{a}={v:.3f}' for a, v in fit['rotation_std_deg'].items())
            if fit['undetermined']:
                cam_values['undetermined'] = ' '.join(fit['undetermined'])
        if 'position_std_motion_m' in fit:  # what the ego-motion alone says of the position, 1 sigma
            cam_values['position_std_motion_m'] = ' '.join(
                f'{a}=' + ('open' if a in fit['position_undetermined'] else f'{v:.3f}')
                for a, v in fit['position_std_motion_m'].items())
        final = q.final_uncertainty.get(name, {})
        if final:  # the final estimate's 1 sigma per axis (after the curriculum)
            for key, fmt in (('rotation_std_deg', '.3f'), ('position_std_m', '.4f')):
                cam_values[f'final_{key}'] = ' '.join(f'{a}={v:{fmt}}' for a, v in final[key].items())
        if age > stale_s:
            statuses.append(_status(node, DiagnosticStatus.STALE, f'camera {name}',
                                         f'no image for {age:.1f} s', cam_values))
        elif name not in node.preparers:
            statuses.append(_status(node, DiagnosticStatus.WARN, f'camera {name}', 'no camera_info yet',
                                         cam_values))
        else:
            statuses.append(_status(node, DiagnosticStatus.OK, f'camera {name}', 'receiving', cam_values))
    return DiagnosticArray(status=statuses)
