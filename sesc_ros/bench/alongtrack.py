"""`sesc bench alongtrack`: where the photometric terms put each camera along the direction of travel.

The translation error of every simulated and real rig lies along the direction of travel (issue
13). This scans each camera's position along the reference camera's optical axis (forward), around
the TRUE extrinsics, and finds the minimum of the spatial term (frame t only) and of the whole
spatial + spatio-temporal term, with the simulator's depth and ego-motion swapped for the trained
networks' one at a time. With true depth and true motion the minimum sits at zero; the variant
that moves it names the cause.
"""

from __future__ import annotations

import numpy as np
import torch

from ..config import Config
from ..method.losses.pose_consistency import pose_consistency_loss
from ..method.model import Forward
from .scale import _parabola_min, simulated_truth

SHIFTS_M = (-0.16, -0.12, -0.08, -0.04, 0.0, 0.04, 0.08, 0.12, 0.16)
CHUNK = 4  # samples per evaluation (the spatial batch of a 6-camera rig is large)
VARIANTS = (('true depth, true motion', False, False), ('net depth, true motion', True, False),
            ('true depth, net motion', False, True), ('net depth, net motion', True, True))
TERMS = {'spatial (t)': (0,), 'spatial + spatio-temporal': (0, -1, 1)}


def _shifted(E: torch.Tensor, cam: int, shift: float) -> torch.Tensor:
    """Extrinsics (N, 4, 4) T_{cam <- ref} with camera ``cam`` moved by ``shift`` metres along the
    reference camera's z: the centre ``p = -R^T t`` becomes ``p + shift e_z``."""
    out = E.clone()
    out[cam, :3, 3] = E[cam, :3, 3] - shift * E[cam, :3, 2]
    return out


def bench_alongtrack(bag: str, cfg: Config, checkpoint: str | None = None, every: int = 4) -> dict:
    """Per camera with a spatial neighbour, per term and variant: the along-track shift [m] of the
    loss minimum from the true position (sub-grid parabola), and the loss curve.

    Around the true extrinsics every term and depth / motion variant; around the checkpoint's
    calibrated rotations (each centre at its true position) the trained networks' terms, and the
    stage-3 objective ``spatial_weight x spatial + pose consistency`` (the temporal term does
    not depend on the extrinsics)."""
    truth = simulated_truth(bag, cfg, checkpoint, every, what='alongtrack')
    model, batch, names, tc = truth.trainer.model, truth.batch, truth.names, truth.trainer.cfg.train
    B, N = batch.size
    H, W = truth.trainer.cfg.model.height, truth.trainer.cfg.model.width
    dev = truth.trainer.device
    E_true = torch.from_numpy(np.stack([truth.ground_truth.camera(n).T_cam_from_ref for n in names])).to(dev)
    with torch.no_grad():
        R_cal = model.rig.rotations().to(E_true)
    centres = -(E_true[:, :3, :3].transpose(-1, -2) @ E_true[:, :3, 3:])[..., 0]
    E_cal = E_true.clone()
    E_cal[:, :3, :3] = R_cal
    E_cal[:, :3, 3] = -(R_cal @ centres[..., None])[..., 0]
    ref = names.index(truth.trainer.cfg.reference_name)
    paired = [c for c in range(N) if c != ref and (model.neighbors[c] or any(c in nb for nb in model.neighbors))]
    with torch.no_grad():
        net_motion = model.predict_poses(batch)
        K = model.intrinsics(batch.K)
        net_depth = model.predict_depth(batch)[0]
    depths = {'true depth': truth.true_depth.flatten(0, 1), 'net depth': net_depth}
    motions = {'true motion': truth.true_motion, 'net motion': net_motion}
    masks = model.masks[:, None].expand(N, B, 1, H, W) if model.use_masks else None
    result: dict = {'samples': B, 'shifts_m': list(SHIFTS_M), 'cameras': {}}
    print(f'{B} moving samples; minimum of each term along the reference camera\'s z (forward), metres '
          'from the true position', flush=True)

    def spatial(depth, motion, E, frames) -> float:
        return _loss(model, batch, depth, motion, K, masks, E, frames)

    def consistency(motion, E) -> float:
        return float(pose_consistency_loss(E, motion, ref, tc.pose_rot_weight, tc.pose_trans_weight)[0])

    def weighted(spatial_term: float, pc: float) -> float:  # as SescModel.losses weighs the spatial term
        return tc.spatial_weight * spatial_term / tc.spatial_levels + pc

    def objective(E: torch.Tensor) -> float:
        return weighted(spatial(net_depth, net_motion, E, TERMS['spatial + spatio-temporal']),
                        consistency(net_motion, E))

    with torch.no_grad():
        E_est = model.rig.stacked().to(E_true)
    # is the calibration at the trained networks' minimum, or would its rotations with the true
    # centres score lower (an optimiser that has not arrived)?
    result['stage3_objective'] = {'calibration': objective(E_est), 'calibrated rotations, true centres':
                                  objective(E_cal), 'truth': objective(E_true)}
    print('stage-3 objective (trained networks): ' + ', '.join(f'{k} {v:.6f}'
                                                              for k, v in result['stage3_objective'].items()))

    def record(cam: dict, key: str, curve: list[float]) -> list[float]:
        best = _parabola_min(SHIFTS_M, curve)
        cam[key] = {'min_shift_m': best, 'loss': [round(v, 6) for v in curve]}
        print(f'  {name:<14}{key:<70} minimum at {best:+.3f} m', flush=True)
        return curve

    for c in paired:
        name = names[c]
        cam = result['cameras'][name] = {}
        for base, E0, variants in (('true rotations', E_true, VARIANTS),
                                   ('calibrated rotations', E_cal, VARIANTS[-1:])):
            shifted = [_shifted(E0, c, d) for d in SHIFTS_M]
            for term, frames in TERMS.items():
                if base != 'true rotations' and frames == (0,):
                    continue
                for label, net_d, net_m in variants:
                    depth = depths['net depth' if net_d else 'true depth']
                    motion = motions['net motion' if net_m else 'true motion']
                    curve = record(cam, f'{base}; {term}; {label}',
                                   [spatial(depth, motion, E, frames) for E in shifted])
                    if net_d and net_m and frames == TERMS['spatial + spatio-temporal']:
                        nets_spatial = curve
            for label, motion in motions.items():
                if base != 'true rotations' and label == 'true motion':
                    continue
                pc = record(cam, f'{base}; pose consistency; {label}', [consistency(motion, E) for E in shifted])
                if label == 'net motion':
                    nets_pc = pc
            record(cam, f'{base}; stage-3 objective; net depth, net motion',
                   [weighted(a, b) for a, b in zip(nets_spatial, nets_pc, strict=True)])
    return result


def _loss(model, batch, depth, motion, K, masks, E, frames) -> float:
    """The spatial term of ``frames`` over all samples, in chunks (the mean of the chunks' terms)."""
    B, N = batch.size
    total, chunks = 0.0, 0
    imgs, times = batch.images, model._capture_times(batch)
    with torch.no_grad():
        for a in range(0, B, CHUNK):
            b = min(a + CHUNK, B)
            d = depth.reshape(B, N, *depth.shape[1:])[a:b].flatten(0, 1)
            m = masks[:, a:b] if masks is not None else None
            out = Forward([d], motion[a:b].float())
            t = times[a:b] if times is not None else None
            total += float(model._spatial(imgs[a:b], out, K[a:b], m, E, frames, None, t)) * (b - a)
            chunks += b - a
    return total / chunks
