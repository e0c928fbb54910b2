"""`sesc bench`: speed and accuracy measurements that print figures (not tests)."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from .calibrate import choose_prior, ingest_bag
from .config import Config
from .evaluation import depth_metrics, extrinsic_errors, mean_errors
from .groundtruth import read_ground_truth
from .ingest.bag_source import open_bag


def bench_render(frames: int = 12) -> dict:
    """Render throughput of one camera of the ddad6 preset at the demo and the paper resolution."""
    from .sim.render import Renderer
    from .sim.rigs import ddad6
    from .sim.trajectory import make_trajectory
    from .sim.world import build_world

    traj = make_trajectory('urban', 20.0, seed=0)
    renderer = Renderer(build_world(traj, seed=0))
    out = {}
    for w, h in ((160, 96), (640, 384)):
        cam = ddad6(w, h).cameras[1]
        renderer.render(cam, traj.pose(1.0) @ cam.T_base_cam)  # warm-up
        t0 = time.perf_counter()
        for i in range(frames):
            renderer.render(cam, traj.pose(1.0 + 0.1 * i) @ cam.T_base_cam)
        fps = frames / (time.perf_counter() - t0)
        out[f'{w}x{h}'] = round(fps, 2)
        print(f'render {w}x{h} (2x2 supersampled + depth): {fps:.2f} images/s on one process')
    return out


def bench_ingest(bag: str, cfg: Config) -> dict:
    """Frames/s of the full ingest (decode + resize + sync + triplets) against a plain rosbags read."""
    t0 = time.perf_counter()
    n = 0
    with open_bag(bag) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            n += 1
    plain = time.perf_counter() - t0
    ing = ingest_bag(bag, cfg, progress=False)
    images = sum(ing.stats.images.values())
    out = {'messages': n, 'images': images, 'plain_read_s': round(plain, 3), 'ingest_s': round(ing.seconds, 3),
           'ingest_images_per_s': round(images / ing.seconds, 1), 'plain_images_per_s': round(images / plain, 1),
           'ratio_ingest_over_plain_time': round(ing.seconds / plain, 2)}
    print(json.dumps(out, indent=2))
    return out


def bench_step(bag: str, cfg: Config, steps: int = 25) -> dict:
    """Trainer step time per stage on a bag's samples (stage 2 is one full-batch step over all)."""
    from .curriculum import STAGE_NAMES
    from .trainer import Trainer

    ing = ingest_bag(bag, cfg, progress=False)
    names = [c.name for c in ing.cfg.cameras]
    out = {}
    for stage in STAGE_NAMES:
        run_cfg = replace(ing.cfg, train=replace(ing.cfg.train, skip_stages=[s for s in STAGE_NAMES if s != stage],
                                                 checkpoint_every=0, stage2_guard=False))
        trainer = Trainer(run_cfg, names, ing.samples, prior=ing.cams.prior_extrinsics())
        trainer.stages[0] = replace(trainer.stages[0], settings=replace(trainer.stages[0].settings, steps=steps + 3))
        for _ in range(3):  # warm-up (first-step allocations, stage 2's ego-motion cache)
            trainer.step()
        t0 = time.perf_counter()
        for _ in range(steps):
            trainer.step()
        out[stage] = round((time.perf_counter() - t0) / steps, 4)
        print(f'{stage:<12} {out[stage]:.3f} s/step ({len(names)} cameras, '
              f'{ing.cfg.model.width}x{ing.cfg.model.height}, batch {ing.cfg.train.batch_size}, '
              f'{torch.get_num_threads()} thread(s), {trainer.device})')
    return out


def _run_variant(ing, cfg: Config, prior, skip: list[str], gt) -> dict:
    from .trainer import Trainer

    tcfg = replace(cfg.train, skip_stages=list(cfg.train.skip_stages) + skip)
    run_cfg = replace(cfg, train=tcfg)
    names = [c.name for c in run_cfg.cameras]
    trainer = Trainer(run_cfg, names, ing.samples, prior=prior)
    E0 = trainer.snapshot().extrinsics
    rows = [('start', *mean_errors(extrinsic_errors(E0, gt.extrinsics(), run_cfg.reference_name)), 0.0)]
    t0 = time.perf_counter()
    current = 0
    while not trainer.finished:
        trainer.step()
        if trainer.stage_index != current:
            errs = extrinsic_errors(trainer.snapshot().extrinsics, gt.extrinsics(), run_cfg.reference_name)
            rows.append((trainer.stages[current].name, *mean_errors(errs), time.perf_counter() - t0))
            current = trainer.stage_index
    E = trainer.snapshot().extrinsics
    final = extrinsic_errors(E, gt.extrinsics(), run_cfg.reference_name)
    # where each camera ended, as its position in the reference frame against the truth's (metres)
    offsets = {n: (np.linalg.inv(E[n])[:3, 3] - np.linalg.inv(G)[:3, 3]).tolist()
               for n, G in gt.extrinsics().items() if n != run_cfg.reference_name}
    return {'stages': rows, 'final': [(e.name, e.translation_m, e.rotation_deg) for e in final],
            'position_error_in_ref': offsets,
            'seconds': time.perf_counter() - t0, 'steps': trainer.global_step, 'samples_seen': trainer.samples_seen,
            'trainer': trainer}


def bench_accuracy(bag: str, cfg: Config, use_prior: bool, ablations: bool = True, depth: bool = False) -> dict:
    """The curriculum on a simulated bag, errors after each stage, and the paper's ablations."""
    from .calibrate import ground_truth_for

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
