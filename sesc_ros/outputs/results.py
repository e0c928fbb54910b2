"""The results folder: calibration YAML, URDF snippet, static_transform_publisher lines, JSON
report and a convergence plot. Every transform states its direction."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import yaml

from ..method.trainer import Snapshot
from ..transforms import matrix_from_quaternion, quaternion_from_matrix, rotation_angle_deg, rpy_from_matrix, transform
from .atomic import atomic_path, write_text_atomic
from .errors import OutputError
from .evaluation import (
    AXES,
    CameraError,
    extrinsic_errors,
    format_table,
    mean_abs_axis_errors,
    mean_abs_rotation_axis_errors,
    mean_errors,
)
from .groundtruth import GroundTruth

FORMAT = 'sesc_calibration/1'
DIRECTION = ('pose_in_ref: pose of the camera optical frame in the reference camera optical frame '
             '(parent = reference frame_id, child = camera frame_id; maps camera points into the reference '
             'frame). T_cam_from_ref is its inverse (SESC E_i).')


def _pose_entry(E: np.ndarray) -> dict:
    pose = np.linalg.inv(E)
    return {'xyz': [round(float(v), 6) for v in pose[:3, 3]],
            'quaternion_xyzw': [round(float(v), 9) for v in quaternion_from_matrix(pose[:3, :3])],
            'rpy_deg': [round(math.degrees(v), 4) for v in rpy_from_matrix(pose[:3, :3])]}


def _rows(M: np.ndarray, digits: int) -> list[list[float]]:
    return [[round(float(v), digits) for v in row] for row in M]


def _camera_entry(name: str, frame_id: str, ref_frame: str, E: np.ndarray) -> dict:
    """The part of a calibration.yaml camera entry that read_calibration reads back."""
    return {'name': name, 'frame_id': frame_id, 'parent_frame_id': ref_frame, 'pose_in_ref': _pose_entry(E),
            'T_cam_from_ref': _rows(E, 9)}


def _write_calibration_yaml(path: Path, doc: dict) -> None:
    write_text_atomic(path, yaml.safe_dump(doc, sort_keys=False, width=120, default_flow_style=None))


def describe_prior(path: str, missing: list[str]) -> str:
    """One line for logs: where the prior came from and which cameras it leaves at the default start."""
    return f'prior: {path}' + (f' (not covering {", ".join(missing)})' if missing else '')


def _change(E: np.ndarray, P: np.ndarray) -> dict[str, float]:
    return {'translation_m': round(float(np.linalg.norm(E[:3, 3] - P[:3, 3])), 6),
            'rotation_deg': round(rotation_angle_deg(E[:3, :3], P[:3, :3]), 4)}


def write_results(out_dir: Path, snap: Snapshot, cameras: list, reference: str,
                  prior: dict[str, np.ndarray] | None, data_used: dict,
                  ground_truth: GroundTruth | None = None, log: list[dict] | None = None,
                  stage_names: list[str] | None = None, camera_info: dict | None = None,
                  sequence_names: list[str] | None = None) -> dict:
    """Write every result file into ``out_dir``; returns the report dict. ``camera_info``
    (name -> ingest.decode.Intrinsics) turns SESC(I) corrections into refined full-resolution K."""
    out_dir = Path(out_dir)
    refined = refined_intrinsics(snap.intrinsics, camera_info or {})
    out_dir.mkdir(parents=True, exist_ok=True)
    frame = {c.name: c.frame_id for c in cameras}
    ref_frame = frame[reference]
    q = snap.quality
    cams = []
    for c in cameras:
        E = snap.extrinsics[c.name]
        entry = _camera_entry(c.name, c.frame_id, ref_frame, E)
        if prior and c.name in prior:
            P = prior[c.name]
            entry['prior_pose_in_ref'] = _pose_entry(P)
            entry['change_from_prior'] = _change(E, P)
        if c.name in snap.intrinsics:  # SESC(I): corrections to the CameraInfo, resolution-independent
            entry['learned_intrinsics'] = {k: round(v, 6) for k, v in snap.intrinsics[c.name].items()}
            if c.name in refined:
                entry['learned_intrinsics']['K'] = _rows(refined[c.name], 4)
                entry['learned_intrinsics']['camera_info_K'] = _rows(camera_info[c.name].K, 4)
        if c.name != reference:
            entry['uncertainty'] = {'rotation_spread_deg': round(q.rot_spread_deg.get(c.name, float('nan')), 5),
                                    'translation_spread_m': round(q.trans_spread_m.get(c.name, float('nan')), 6),
                                    'what': 'RMS spread of the estimate over the last window of steps'}
            if c.name in q.final_uncertainty:
                entry['uncertainty'].update(_final_entry(q.final_uncertainty[c.name]))
        cams.append(entry)
    doc = {
        'format': FORMAT, 'direction': DIRECTION, 'reference': reference, 'reference_frame_id': ref_frame,
        'stage_reached': snap.stage, 'finished': snap.finished, 'steps': snap.global_step,
        'converged': q.converged, 'convergence_reason': q.reason,
        'quality': {'loss_trend_per_window': round(q.loss_trend, 5), 'mean_speed_mps': round(q.mean_speed, 3),
                    'turning_fraction': round(q.turning_fraction, 3),
                    'rotation_change_deg_last_window': {k: round(v, 5) for k, v in q.rot_change_deg.items()},
                    'translation_change_m_last_window': {k: round(v, 6) for k, v in q.trans_change_m.items()},
                    'stage2_rotation_fit': q.rotation_fit},
        'data_used': data_used, 'cameras': cams,
    }
    if snap.sequence_extrinsics:  # per-sequence residuals: each drive's own rig beside the shared one
        names = sequence_names or [str(q) for q in range(len(snap.sequence_extrinsics))]
        doc['per_sequence'] = [
            {'sequence': names[q],
             'cameras': [{'name': c.name, 'pose_in_ref': _pose_entry(E[c.name]),
                          'residual': _change(E[c.name], snap.extrinsics[c.name])} for c in cameras]}
            for q, E in enumerate(snap.sequence_extrinsics)]
    _write_calibration_yaml(out_dir / 'calibration.yaml', doc)
    write_text_atomic(out_dir / 'calibration.urdf.xml', urdf_snippet(snap.extrinsics, cameras, reference))
    write_text_atomic(out_dir / 'static_transforms.sh', static_transform_lines(snap.extrinsics, cameras, reference))
    report = dict(doc)
    if ground_truth is not None:
        errs = extrinsic_errors(snap.extrinsics, ground_truth.extrinsics(), reference)
        t, r = mean_errors(errs)
        report['errors_vs_ground_truth'] = {'cameras': [asdict(e) for e in errs],
                                            'mean_translation_m': t, 'mean_rotation_deg': r,
                                            'mean_abs_position_error_m': dict(zip(AXES, mean_abs_axis_errors(errs),
                                                                                  strict=True)),
                                            'mean_abs_rotation_error_deg': dict(zip(
                                                AXES, mean_abs_rotation_axis_errors(errs), strict=True))}
        focal = intrinsics_errors(refined, camera_info or {}, ground_truth)
        if focal:
            report['intrinsics_vs_ground_truth'] = focal
    write_text_atomic(out_dir / 'report.json', json.dumps(report, indent=2))
    if log:
        plot_convergence(out_dir / 'convergence.png', log, reference, ground_truth, stage_names or [])
    return report


def _final_entry(final: dict[str, dict]) -> dict:
    """A camera's final 1-sigma per axis (and the Newton step inside it), rounded for the files."""
    out = {k: {a: round(float(v), 6) for a, v in axes.items()} for k, axes in final.items()}
    out['what_std'] = ('1 sigma of the final estimate per axis of the reference camera (rotation about x / y / z: '
                       'pitch / yaw / roll; centre along x / y / z): the photometric objective\'s spread over the '
                       'drive and its distance to the frozen networks\' minimum (method/photometric_uncertainty.py)')
    return out


def refined_intrinsics(corrections: dict[str, dict[str, float]], camera_info: dict) -> dict[str, np.ndarray]:
    """Full-resolution K of each camera with its SESC(I) corrections applied."""
    out = {}
    for name, c in corrections.items():
        if name not in camera_info:
            continue
        intr = camera_info[name]
        K = np.array(intr.K, float)
        K[0, 0] *= c['fx_scale']
        K[1, 1] *= c['fy_scale']
        K[0, 2] += c['cx_shift_of_width'] * intr.width
        K[1, 2] += c['cy_shift_of_height'] * intr.height
        out[name] = K
    return out


def intrinsics_errors(refined: dict[str, np.ndarray], camera_info: dict,
                      ground_truth: GroundTruth | None) -> dict[str, dict[str, float]]:
    """Focal-length and principal-point errors of CameraInfo and of the refined K against ground truth."""
    if ground_truth is None:
        return {}
    out = {}
    for name, K in refined.items():
        g = next((c for c in ground_truth.cameras if c.name == name), None)
        if g is None or g.K is None:
            continue
        K0 = camera_info[name].K
        out[name] = {'camera_info_focal_error_pct': round(float(100 * (K0[0, 0] / g.K[0, 0] - 1)), 3),
                     'learned_focal_error_pct': round(float(100 * (K[0, 0] / g.K[0, 0] - 1)), 3),
                     'learned_principal_point_error_px': round(float(np.linalg.norm(K[:2, 2] - g.K[:2, 2])), 3)}
    return out


def write_calibration_file(path: Path, extrinsics: dict[str, np.ndarray], cameras: list, reference: str) -> Path:
    """A bare calibration.yaml (no training record), e.g. a bag's /tf_static as a prior for the node."""
    ref_frame = {c.name: c.frame_id for c in cameras}[reference]
    cams = [_camera_entry(c.name, c.frame_id, ref_frame, extrinsics[c.name]) for c in cameras if c.name in extrinsics]
    doc = {'format': FORMAT, 'direction': DIRECTION, 'reference': reference, 'reference_frame_id': ref_frame,
           'cameras': cams}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_calibration_yaml(path, doc)
    return path


def urdf_snippet(E: dict[str, np.ndarray], cameras: list, reference: str) -> str:
    frame = {c.name: c.frame_id for c in cameras}
    lines = ['<!-- sesc_ros calibration: origin = pose of the child (camera optical frame) in the parent',
             '     (reference camera optical frame), URDF fixed-axis rpy in radians. -->']
    for c in cameras:
        if c.name == reference:
            continue
        pose = np.linalg.inv(E[c.name])
        xyz = ' '.join(f'{v:.6f}' for v in pose[:3, 3])
        rpy = ' '.join(f'{v:.6f}' for v in rpy_from_matrix(pose[:3, :3]))
        lines += [f'<joint name="{frame[reference]}_to_{c.frame_id}" type="fixed">',
                  f'  <parent link="{frame[reference]}"/>', f'  <child link="{c.frame_id}"/>',
                  f'  <origin xyz="{xyz}" rpy="{rpy}"/>', '</joint>']
    return '\n'.join(lines) + '\n'


def static_transform_lines(E: dict[str, np.ndarray], cameras: list, reference: str) -> str:
    frame = {c.name: c.frame_id for c in cameras}
    lines = ['#!/bin/sh', '# pose of each camera in the reference camera frame (parent -> child)']
    for c in cameras:
        if c.name == reference:
            continue
        pose = np.linalg.inv(E[c.name])
        x, y, z = pose[:3, 3]
        qx, qy, qz, qw = quaternion_from_matrix(pose[:3, :3])
        lines.append(f'ros2 run tf2_ros static_transform_publisher --x {x:.6f} --y {y:.6f} --z {z:.6f} '
                     f'--qx {qx:.9f} --qy {qy:.9f} --qz {qz:.9f} --qw {qw:.9f} '
                     f'--frame-id {frame[reference]} --child-frame-id {c.frame_id} &')
    return '\n'.join(lines) + '\nwait\n'


def read_calibration(path: Path) -> tuple[str, dict[str, np.ndarray]]:
    """(reference, name -> T_cam_from_ref) from a calibration.yaml or a results folder."""
    path = Path(path)
    if path.is_dir():
        path = path / 'calibration.yaml'
    if not path.exists():
        raise FileNotFoundError(f'result: {path} does not exist')
    doc = yaml.safe_load(path.read_text()) or {}
    if doc.get('format') != FORMAT:
        raise OutputError(f'result {path}: format must be {FORMAT!r}, got {doc.get("format")!r}')
    out = {}
    for c in doc['cameras']:
        if 'T_cam_from_ref' in c:
            out[c['name']] = np.asarray(c['T_cam_from_ref'], float)
        else:
            p = c['pose_in_ref']
            pose = transform(matrix_from_quaternion(p['quaternion_xyzw']), np.asarray(p['xyz']))
            out[c['name']] = np.linalg.inv(pose)
    return doc['reference'], out


def load_prior(path: str | Path, reference: str, names: list[str]) -> tuple[dict[str, np.ndarray], list[str]]:
    """A saved calibration as the rig prior: (name -> T_cam_from_ref, cameras it does not cover).

    A file calibrated against another reference camera is re-expressed in ``reference`` (which it
    must hold); cameras it lacks start from the default initialisation.
    """
    try:
        file_ref, T = read_calibration(Path(path))
    except (OSError, ValueError, KeyError) as exc:
        raise OutputError(f'ingest.prior_file: {exc}') from None
    if reference != file_ref:
        if reference not in T:
            raise OutputError(f'ingest.prior_file: {path} has reference {file_ref!r} and no camera {reference!r} '
                             f'to re-express it in')
        to_file_ref = np.linalg.inv(T[reference])  # T_fileref_from_ref
        T = {n: E @ to_file_ref for n, E in T.items()}
    prior = {n: T[n] for n in names if n in T}
    return prior, [n for n in names if n not in T]


def evaluate_table(result: Path, gt: GroundTruth) -> tuple[str, list[CameraError]]:
    reference, pred = read_calibration(result)
    if reference != gt.reference:
        raise OutputError(f'result reference {reference!r} differs from the ground truth reference {gt.reference!r}')
    errs = extrinsic_errors(pred, gt.extrinsics(), reference)
    return format_table(errs, f'errors of {result} against ground truth (T_cam<-ref, reference {reference})'), errs


def plot_convergence(path: Path, log: list[dict], reference: str, gt: GroundTruth | None,
                     stage_names: list[str]) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    steps = np.array([r['global_step'] for r in log])
    names = [n for n in log[-1]['extrinsics'] if n != reference]
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    E_gt = gt.extrinsics() if gt else None
    for n in names:
        Es = np.array([r['extrinsics'][n] for r in log])
        if E_gt is not None:
            G = E_gt[n]
            t = np.linalg.norm(Es[:, :3, 3] - G[:3, 3], axis=1)
            cos = np.clip((np.einsum('kij,ij->k', Es[:, :3, :3], G[:3, :3]) - 1) / 2, -1, 1)
            axes[0].semilogy(steps, np.degrees(np.arccos(cos)) + 1e-4, label=n)
            axes[1].semilogy(steps, t + 1e-5, label=n)
        else:
            ref0 = Es[0]
            cos = np.clip((np.einsum('kij,ij->k', Es[:, :3, :3], ref0[:3, :3]) - 1) / 2, -1, 1)
            axes[0].plot(steps, np.degrees(np.arccos(cos)), label=n)
            axes[1].plot(steps, np.linalg.norm(Es[:, :3, 3] - ref0[:3, 3], axis=1), label=n)
    axes[0].set_ylabel('rotation error [deg]' if E_gt is not None else 'rotation change from start [deg]')
    axes[1].set_ylabel('translation error [m]' if E_gt is not None else 'translation change from start [m]')
    total = np.array([r['losses'].get('total', np.nan) for r in log])
    axes[2].semilogy(steps, np.abs(total) + 1e-9, color='k', lw=0.8)
    axes[2].set_ylabel('stage loss')
    axes[2].set_xlabel('step')
    stages = [r['stage'] for r in log]
    for i in range(1, len(stages)):
        if stages[i] != stages[i - 1]:
            for ax in axes:
                ax.axvline(steps[i], color='grey', ls='--', lw=0.8)
            axes[0].text(steps[i], axes[0].get_ylim()[1], f' {stages[i]}', va='top', fontsize=8)
    if stages:
        axes[0].text(steps[0], axes[0].get_ylim()[1], f' {stages[0]}', va='top', fontsize=8)
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].set_title('sesc_ros calibration convergence' + (' (errors vs ground truth)' if E_gt is not None else ''))
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format='png')
    plt.close(fig)
