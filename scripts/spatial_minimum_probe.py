"""Where the frozen spatial term puts its minimum around the TRUE extrinsics, every axis of every camera.

    .venv/bin/python scripts/spatial_minimum_probe.py BAG CONFIG [RESULTS/checkpoint.pt] [--every 8]
                                                      [--variants tt,nt,tn,nn] [--held-out] [--frames 1]
                                                      [--descent STEPS [--full-batch]] [--set KEY=VALUE]

`sesc bench alongtrack` scans one camera at a time along the direction of travel. This asks the
joint question for all cameras and all six axes at once: from the truth, the Newton step of the
spatial + spatio-temporal term (the polish's objective, the networks frozen) over every ``--every``-th
moving sample, shortened to the objective's lowest value along it (``line_search``), with the
simulator's depth (depth.npz) and ego-motion (trajectory.csv) swapped for the checkpoint's networks'
one at a time (t = true, n = net; depth first). The step is where that objective's minimum lies,
minus the truth: a variant whose step is large names the input that moves the minimum.

``--held-out`` also scores the truth and truth + step on the samples in between (``every / 2``
later): a step that fits the probe's samples' noise along a flat direction scores worse there.

Rotations are printed as the camera's pose error (rotation vector about the reference camera's
x right / y down / z forward, degrees), as the error table's ``about x / y / z`` column reads a
calibration's (``CameraError.rotation_error_deg``); centres in millimetres of the reference frame.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from sesc_ros.bench.scale import depth_median_ratios, simulated_truth
from sesc_ros.config import load_config
from sesc_ros.method.geometry import axis_angle_to_matrix, matrix_to_axis_angle
from sesc_ros.method.losses import view_synthesis
from sesc_ros.method.model import Forward
from sesc_ros.method.photometric_uncertainty import CHUNK, FrozenObjective, curvature, line_search
from sesc_ros.method.turn_alignment import estimate_for_model

DEPTH_NAMES = {'t': 'true depth', 'n': 'net depth', 'u': 'net depth in the upper half, true below',
               'l': 'net depth in the lower half, true above'}
# the ego-motion in the spatio-temporal pairs: the simulator's, the pose net's, or one part of each
MOTION_NAMES = {'t': 'true motion', 'n': 'net motion', 'r': 'net rotation, true translation',
                'x': 'true rotation, net translation', 'l': 'net motion at the true translation length',
                'a': 'net motion turning about the true axis', 'g': 'net motion turning by the true angle',
                'm': "net motion turning about each camera's mean net axis",
                'p': 'net motion, its axis made square to its own direction of travel'}


def _sample_with(mode_with: str) -> None:
    """Every bilinear ``grid_sample`` of this process (the warps') with ``mode_with`` instead."""
    plain = torch.nn.functional.grid_sample

    def sample(inp, grid, mode_='bilinear', padding_mode='zeros', align_corners=None, mode=None):
        chosen = mode or mode_
        return plain(inp, grid, mode_with if chosen == 'bilinear' else chosen, padding_mode, align_corners)

    torch.nn.functional.grid_sample = sample


def _variant_name(key: str) -> str:
    return f'{DEPTH_NAMES[key[0]]}, {MOTION_NAMES[key[1]]}'


def _hybrid_motions(true: torch.Tensor, net: torch.Tensor) -> dict[str, torch.Tensor]:
    """(B, N, 2, 4, 4) motions by MOTION_NAMES key."""
    net = net.to(true)
    rot, trans = net.clone(), net.clone()
    rot[..., :3, 3] = true[..., :3, 3]
    trans[..., :3, :3] = true[..., :3, :3]
    length = net.clone()
    t = net[..., :3, 3]
    true_length = true[..., :3, 3].norm(dim=-1, keepdim=True)
    length[..., :3, 3] = t * (true_length / t.norm(dim=-1, keepdim=True).clamp_min(1e-9))
    w_net, w_true = matrix_to_axis_angle(net[..., :3, :3]), matrix_to_axis_angle(true[..., :3, :3])
    angle_net, angle_true = w_net.norm(dim=-1, keepdim=True), w_true.norm(dim=-1, keepdim=True)
    axis, angle = net.clone(), net.clone()
    axis[..., :3, :3] = axis_angle_to_matrix(w_true / angle_true.clamp_min(1e-12) * angle_net)
    angle[..., :3, :3] = axis_angle_to_matrix(w_net / angle_net.clamp_min(1e-12) * angle_true)
    # one axis per camera for the whole drive: the angle-weighted mean of its net axes, signed per turn
    sign = torch.sign(w_net[..., 1:2]).where(w_net[..., 1:2] != 0, torch.ones_like(w_net[..., 1:2]))  # optical y: down
    mean_axis = (w_net * sign).sum(dim=(0, 2), keepdim=True)
    mean_axis = mean_axis / mean_axis.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    fixed = net.clone()
    fixed[..., :3, :3] = axis_angle_to_matrix(mean_axis * sign * angle_net)
    # planar driving without side slip turns about an axis square to the direction of travel
    heading = t / t.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    square = w_net - (w_net * heading).sum(-1, keepdim=True) * heading
    square = square / square.norm(dim=-1, keepdim=True).clamp_min(1e-12) * angle_net
    perp = net.clone()
    perp[..., :3, :3] = axis_angle_to_matrix(square)
    return {'t': true, 'n': net, 'r': rot, 'x': trans, 'l': length, 'a': axis, 'g': angle, 'm': fixed, 'p': perp}


def _chunks(batch, depth, motion, idx):
    return [(batch.select(idx[a:a + CHUNK]), Forward([depth[idx[a:a + CHUNK]].flatten(0, 1)],
                                                     motion[idx[a:a + CHUNK]].float()))
            for a in range(0, len(idx), CHUNK)]


def _erode_validity() -> None:
    """Patch the view-synthesis warps so that a pixel counts only when its whole 3x3 window is valid."""
    plain = view_synthesis._warp_masked

    def eroded(*args, **kwargs):
        warped, valid = plain(*args, **kwargs)
        return warped, 1.0 - torch.nn.functional.max_pool2d(1.0 - valid, 3, 1, 1)

    view_synthesis._warp_masked = eroded


def _descent(model, objective: FrozenObjective, steps: int, frames: int, E_true: torch.Tensor,
             full_batch: bool = False, window: int = 50) -> torch.Tensor:
    """The polish's optimiser on ``theta`` from zero (the truth): Adam at 1e-3, one chunk a step in a
    seeded random order (``full_batch``: all of them), the autograd gradient (which, unlike the line
    search's values, does not see pixels entering or leaving the overlap); returns the mean
    ``theta`` of the last ``window`` steps."""
    per_chunk = [FrozenObjective(model, [c], frames, 1, False, extrinsics=E_true) for c in objective.chunks]
    theta = torch.zeros(objective.p, dtype=torch.float64, device=E_true.device, requires_grad=True)
    opt = torch.optim.Adam([theta], lr=1e-3)
    rng = np.random.default_rng(0)
    tail = []
    for k in range(steps):
        part = objective if full_batch else per_chunk[int(rng.integers(len(per_chunk)))]
        theta.grad = part.gradient(theta.detach())
        opt.step()
        if k >= steps - window:
            tail.append(theta.detach().clone())
        if (k + 1) % 100 == 0:
            d = theta.detach().reshape(-1, 6)
            print(f'   step {k + 1}: mean |rotation| {np.degrees(float(d[:, :3].norm(dim=1).mean())):.3f} deg, '
                  f'mean |centre| {1000 * float(d[:, 3:].norm(dim=1).mean()):.1f} mm', flush=True)
    return torch.stack(tail).mean(0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('bag')
    ap.add_argument('config')
    ap.add_argument('checkpoint', nargs='?', default='',
                    help='a results checkpoint.pt (without: untrained networks, for the true-depth variants)')
    ap.add_argument('--every', type=int, default=8)
    ap.add_argument('--variants', default='tt,nt,tn,nn',
                    help='depth (t / n, or net in one half: u / l) then motion (t / n, or a mix: r / x / l / a / '
                         'g / m / p, MOTION_NAMES) per variant')
    ap.add_argument('--held-out', action='store_true')
    ap.add_argument('--descent', type=int, default=0, metavar='STEPS',
                    help='instead of the Newton step: Adam (1e-3, one chunk of 4 samples a step, as the polish) '
                         'from the truth for STEPS steps, the drift of the mean of the last 50')
    ap.add_argument('--full-batch', action='store_true',
                    help='with --descent: every probe sample in every step (the gradient flow, without the noise)')
    ap.add_argument('--erode', action='store_true',
                    help='drop the pixels whose 3x3 SSIM window reaches outside the source view (a test of '
                         'whether the overlap\'s edge, where the window sees the warp\'s zero fill, moves the minimum)')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override a config value, e.g. --set model.width=320 --set model.height=192')
    ap.add_argument('--rescale-net-depth', action='store_true',
                    help="each camera's net depth divided by its median ratio to the true depth (a per-camera "
                         'scale error taken out: what the net depth\'s shape alone does to the minimum)')
    ap.add_argument('--rotations-only', action='store_true',
                    help='the Newton step in the rotations alone, the centres held at the truth')
    ap.add_argument('--frames', type=int, default=0, choices=(0, 1),
                    help='1: same-time pairs alone (spatial_frames 1); 0: also the spatio-temporal pairs')
    ap.add_argument('--align-turns', choices=('net', 'road'), default='',
                    help='the net motion turns about one axis per camera by the odometry\'s signed angle '
                         '(train.align_turns, method/turn_alignment.py)')
    ap.add_argument('--sampler', choices=('bilinear', 'bicubic'), default='bilinear',
                    help="the warps' image sampler (the code's is bilinear; bicubic asks whether the 1x floor is "
                         "the sampler's sub-pixel bias)")
    args = ap.parse_args()
    if args.sampler != 'bilinear':
        _sample_with(args.sampler)
    if args.erode:
        _erode_validity()
    half = max(args.every // 2, 1)
    cfg = load_config(args.config, args.set)
    truth = simulated_truth(args.bag, cfg, args.checkpoint, half if args.held_out else args.every,
                            what='minimum')
    model, batch, names = truth.trainer.model, truth.batch, truth.names
    B, N = batch.size
    fit = list(range(0, B, 2)) if args.held_out else list(range(B))
    held = list(range(1, B, 2)) if args.held_out else []
    dev = truth.trainer.device
    E_true = torch.from_numpy(np.stack([truth.ground_truth.camera(n).T_cam_from_ref for n in names])).to(dev)
    if args.align_turns:
        found = estimate_for_model(model, truth.trainer.source, dev, args.align_turns, cfg.train.align_turns_rows)
        assert found is not None, 'no moving samples'
        model.turn_axes = found[0]
        print('turning axes:', ', '.join(f'{n} {f.source} {f.axis} {f.tilt_deg:.2f} deg {f.reason}'
                                         for n, f in zip(names, found[1], strict=True)), flush=True)
    with torch.no_grad():
        net_motion = model.predict_poses(batch)
        net_depth = model.predict_depth(batch)[0]
        net_depth = net_depth.reshape(B, N, 1, *batch.images.shape[-2:])
    if args.rescale_net_depth:
        ratio = depth_median_ratios(net_depth, truth.true_depth)
        print('net depth / true depth per camera, taken out:',
              ' '.join(f'{n} {float(r):.4f}' for n, r in zip(names, ratio, strict=True)), flush=True)
        net_depth = net_depth / ratio.view(1, N, 1, 1, 1)
    upper = torch.arange(net_depth.shape[-2], device=net_depth.device)[:, None] < net_depth.shape[-2] // 2
    depths = {'t': truth.true_depth, 'n': net_depth, 'u': torch.where(upper, net_depth, truth.true_depth),
              'l': torch.where(upper, truth.true_depth, net_depth)}
    motions = _hybrid_motions(truth.true_motion, net_motion)
    others = [n for i, n in enumerate(names) if i != model.ref_index]
    print(f'{len(fit)} samples' + (f', {len(held)} held out' if held else ''), flush=True)
    for key in args.variants.split(','):
        t0 = time.perf_counter()
        depth, motion = depths[key[0]], motions[key[1]]
        objective = FrozenObjective(model, _chunks(batch, depth, motion, fit), args.frames, 1, False,
                                    extrinsics=E_true)
        if args.descent:
            step = _descent(model, objective, args.descent, args.frames, E_true, args.full_batch)
            line = f'{_variant_name(key)} ({time.perf_counter() - t0:.0f} s): Adam from the truth, where it went'
        else:
            g = objective.gradient(torch.zeros(objective.p, dtype=torch.float64, device=dev))
            H = curvature(objective)
            if args.rotations_only:  # rows / columns of the centres out: those stay at the truth
                rot = torch.tensor([i % 6 < 3 for i in range(objective.p)], device=dev)
                H = H * rot[:, None] * rot[None, :] + torch.diag((~rot).to(H.dtype))
                g = g * rot
            vals, vecs = torch.linalg.eigh(H)
            keep = vals > 1e-9 * vals.abs().max()
            step = line_search(objective, -((vecs[:, keep] / vals[keep]) @ vecs[:, keep].T @ g))
            line = f'{_variant_name(key)} ({time.perf_counter() - t0:.0f} s): minimum minus truth'
        if held:
            other = FrozenObjective(model, _chunks(batch, depth, motion, held), args.frames, 1, False,
                                    extrinsics=E_true)
            zero = torch.zeros_like(step)
            line += (f'; objective at truth / at the step: probe samples {objective.value(zero):.6f} / '
                     f'{objective.value(step):.6f}, held out {other.value(zero):.6f} / {other.value(step):.6f}')
        print(line, flush=True)
        off = step.cpu().numpy()
        for j, n in enumerate(others):
            # perturb's w rotates T_{cam <- ref} as R exp([w]): the camera's pose turns by -w
            rot = -np.degrees(off[6 * j:6 * j + 3])
            pos = 1000 * off[6 * j + 3:6 * j + 6]
            print(f'   {n:12s} pose rotation x/y/z deg {rot[0]:+.3f} {rot[1]:+.3f} {rot[2]:+.3f}   '
                  f'centre x/y/z mm {pos[0]:+6.1f} {pos[1]:+6.1f} {pos[2]:+6.1f}', flush=True)


if __name__ == '__main__':
    main()
