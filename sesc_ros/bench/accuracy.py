"""`sesc bench accuracy`: the curriculum on a simulated bag, errors after each stage, ablations, depth."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from ..calibrate import CURVE_EVERY, choose_prior, curve_point, ingest_bag
from ..config import Config
from ..outputs.evaluation import depth_metrics, extrinsic_errors, mean_errors
from ..outputs.groundtruth import read_ground_truth
from ..outputs.plots import plot_time_to_accuracy


def _run_variant(ing, cfg: Config, prior, skip: list[str], gt) -> dict:
    from ..method.trainer import Trainer

    tcfg = replace(cfg.train, skip_stages=list(cfg.train.skip_stages) + skip)
    run_cfg = replace(cfg, train=tcfg)
    names = [c.name for c in run_cfg.cameras]
    trainer = Trainer(run_cfg, names, ing.samples, prior=prior)
    E0 = trainer.snapshot().extrinsics
    rows = [('start', *mean_errors(extrinsic_errors(E0, gt.extrinsics(), run_cfg.reference_name)), 0.0)]
    t0 = time.perf_counter()
    current = 0
    curve = [(0, 0.0, trainer.stage.name, *rows[0][1:3])]  # (step, seconds, stage, m, deg): time-to-accuracy
    while not trainer.finished:
        stage = trainer.stage.name
        trainer.step()
        if trainer.global_step % CURVE_EVERY == 0 or trainer.stage_index != current:
            curve.append(curve_point(trainer.snapshot(), time.perf_counter() - t0, stage, gt, run_cfg.reference_name))
        if trainer.stage_index != current:
            rows.append((trainer.stages[current].name, *curve[-1][3:], time.perf_counter() - t0))
            current = trainer.stage_index
    E = trainer.snapshot().extrinsics
    final = extrinsic_errors(E, gt.extrinsics(), run_cfg.reference_name)
    # where each camera ended, as its position in the reference frame against the truth's (metres)
    offsets = {n: (np.linalg.inv(E[n])[:3, 3] - np.linalg.inv(G)[:3, 3]).tolist()
               for n, G in gt.extrinsics().items() if n != run_cfg.reference_name}
    return {'stages': rows, 'curve': curve, 'stage_ends': trainer.stage_ends,
            'final': [(e.name, e.translation_m, e.rotation_deg) for e in final],
            'position_error_in_ref': offsets,
            'seconds': time.perf_counter() - t0, 'steps': trainer.global_step, 'samples_seen': trainer.samples_seen,
            'trainer': trainer}


def bench_accuracy(bag: str, cfg: Config, use_prior: bool, ablations: bool = True, depth: bool = False,
                   plot: str | Path | None = None) -> dict:
    """The curriculum on a simulated bag, errors after each stage, and the paper's ablations."""
    from ..calibrate import ground_truth_for

    ing = ingest_bag(bag, cfg, progress=False)
    gt = ground_truth_for(read_ground_truth(Path(bag) / 'ground_truth.yaml'), ing.cams)
    prior = choose_prior(ing, [c.name for c in ing.cfg.cameras], use_prior)
    variants = {'full': []}
    if ablations:
        variants.update({'without stage 2 (rotation)': ['rotation'], 'without stage 3 (extrinsics)': ['extrinsics']})
    results = {}
    for label, skip in variants.items():
        print(f'--- {label} ---', flush=True)
        r = _run_variant(ing, ing.cfg, prior, skip, gt)
        for name, t, rot, sec in r['stages']:
            print(f'{label:32s} after {name:12s} {t:8.4f} m {rot:8.4f} deg  ({sec:6.1f} s)', flush=True)
        for end in r['stage_ends']:
            print(f'{label:32s} {end["stage"]:12s} {end["steps"]} of {end["cap"]} steps: {end["reason"]}')
        if depth and label == 'full':
            r['depth'] = depth_eval(r['trainer'], ing, Path(bag))
        r.pop('trainer')
        results[label] = r
    if depth:
        print('--- SESC-dagger (no extrinsics: temporal losses only, same step budget) ---', flush=True)
        dag_cfg = replace(ing.cfg, train=replace(ing.cfg.train, use_extrinsics=False))
        r = _run_variant(ing, dag_cfg, prior, [], gt)
        r['depth'] = depth_eval(r.pop('trainer'), ing, Path(bag))
        results['SESC-dagger'] = r
    if plot:
        plot_time_to_accuracy(Path(plot), {k: v for k, v in results.items() if k != 'SESC-dagger'},
                              f'{Path(bag).name}: error against training time ({torch.get_num_threads()} threads)')
        print(f'time-to-accuracy plot: {plot}', flush=True)
    return results


def depth_eval(trainer, ing, bag: Path) -> dict:
    """Depth metrics of the trained depth net against the simulator's depth maps (depth.npz)."""
    path = bag / 'depth.npz'
    if not path.exists():
        return {'error': f'{path} missing (simulate with --depth)'}
    gt = np.load(path)
    stamps = gt['stamps_ns']  # (frames, cameras) capture stamps
    names = [c.name for c in ing.cfg.cameras]
    ref = names.index(ing.cfg.reference_name)
    sim_names = [n for n in gt.files if n != 'stamps_ns']
    metrics = []
    trainer.model.eval()
    with torch.no_grad():
        for s in ing.samples[::4]:
            frame = int(np.argmin(np.abs(stamps[:, 0] - s.stamp_ns))) if ref == 0 else int(
                np.argmin(np.abs(stamps.min(1) - s.stamp_ns)))
            img = torch.from_numpy(s.images[:, 1]).permute(0, 3, 1, 2).float().div(255).to(trainer.device)
            fx = torch.from_numpy(s.K[:, 0, 0]).float().to(trainer.device)
            pred = trainer.model.depth_net(img, fx)[0][:, 0].cpu().numpy()
            for i, n in enumerate(names):
                if n not in sim_names:
                    continue
                g = gt[n][frame].astype(np.float32)
                if g.shape != pred[i].shape:
                    import cv2
                    g = cv2.resize(g, pred[i].shape[::-1], interpolation=cv2.INTER_NEAREST)
                metrics.append(depth_metrics(pred[i], g, max_depth=200.0))
    return {k: float(np.mean([m[k] for m in metrics])) for k in metrics[0]} if metrics else {}
