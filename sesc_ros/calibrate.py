"""Offline calibration of a recorded bag (`sesc calibrate`) and stage-1 pretraining (`sesc pretrain`)."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from .config import Config
from .ingest.bag_health import BagHealth
from .ingest.bag_source import BagCameras, open_bag, replay, resolve_cameras
from .ingest.pipeline import DROP_REASONS, IngestStats
from .method.convergence import WARN_REASONS
from .method.curriculum import hires_factor
from .method.distributed import DistContext, from_environment
from .method.networks import select_device
from .method.step_guard import TrainingDivergedError
from .method.trainer import Snapshot, Trainer
from .outputs.evaluation import extrinsic_errors, format_table, mean_errors
from .outputs.groundtruth import GroundTruth, GroundTruthCamera, read_ground_truth
from .outputs.overlay import write_overlays
from .outputs.plots import plot_time_to_accuracy
from .outputs.results import describe_prior, load_prior, write_results
from .outputs.uncertainty_table import format_uncertainty
from .progress import progress_bar
from .sample import Sample

CURVE_EVERY = 25  # steps between two points of the error-against-time curve (with ground truth)


def describe_turn_alignment(stage: str, facts: dict[str, dict]) -> str:
    """One line: each camera's turning axis in the stage (the road's normal or the pose net's), and how
    often the net's own rotation had turned the other way from the odometry."""
    parts = []
    for n, f in facts.items():
        if f['source'] == 'none':
            parts.append(f"{n}: its own axis ({f['reason']})")
            continue
        axis = (f"the road's normal, {f['tilt_deg']:.2f} deg from the net's axis" if f['source'] == 'road'
                else "the net's mean axis" + (f" ({f['reason']})" if f['reason'] else ''))
        parts.append(f"{n}: {axis}; the net had turned {100 * f['wrong_way']:.0f} % of the turns the other way")
    return f"stage {stage}: each camera turns about one axis by the odometry's signed angle: " + ' | '.join(parts)


def curve_point(snap: Snapshot, seconds: float, stage: str, gt: GroundTruth, reference: str) -> tuple:
    """One point of the time-to-accuracy curve: (step, seconds, stage, mean m, mean deg)."""
    return (snap.global_step, round(seconds, 2), stage,
            *mean_errors(extrinsic_errors(snap.extrinsics, gt.extrinsics(), reference)))


@dataclass
class IngestedBag:
    cfg: Config            # with cameras / reference resolved against the bag
    cams: BagCameras
    samples: list[Sample]
    stats: IngestStats
    seconds: float
    health: BagHealth      # what the bag's files held: truncation, damage skipped, messages recovered


def ingest_bag(bag: str | Path, cfg: Config, progress: bool = True) -> IngestedBag:
    """Decode, synchronise and gate a whole bag into training samples (the node's pipeline)."""
    t0 = time.perf_counter()
    samples: list[Sample] = []
    with open_bag(bag, strict=cfg.ingest.strict) as reader:
        health = reader.health
        summary = health.summary()
        if summary:
            print(f'bag {bag}:\n  ' + summary.replace('\n', '\n  '), file=sys.stderr)
        cams = resolve_cameras(reader, cfg)
        bar = progress_bar(progress, desc=f'ingest {Path(bag).name}', unit='msg')

        def tick(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.set_postfix(samples=len(samples), refresh=False)
            bar.refresh()

        stats = replay(reader, cfg, cams, samples.append, progress=tick, hires=hires_factor(cfg.train))
        bar.close()
    resolved = replace(cfg, cameras=cams.cameras, reference=cams.reference)
    resolved.validate()
    return IngestedBag(resolved, cams, samples, stats, time.perf_counter() - t0, health)


def parameter_fingerprint(model: torch.nn.Module) -> str:
    """A short hash of every parameter (not BatchNorm statistics, which each rank updates itself)."""
    import hashlib

    h = hashlib.sha256()
    for name, p in sorted(model.named_parameters()):
        h.update(name.encode())
        h.update(p.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _cameras_of(bag: Path, cfg: Config) -> BagCameras:
    with open_bag(bag) as reader:
        return resolve_cameras(reader, cfg)


def describe_ingest(ing: IngestedBag) -> str:
    d = ing.stats.as_dict()
    lines = [f'{d["rig_frames"]} rig frames, {d["samples"]} training samples, {d["velocities"]} velocity messages']
    if ing.cams.lever_note:
        lines.append(ing.cams.lever_note)
    for reason, n in sorted(d['dropped'].items()):
        if n:
            lines.append(f'  dropped {n:5d}: {reason} ({DROP_REASONS.get(reason, reason)})')
    return '\n'.join(lines)


def ground_truth_for(gt: GroundTruth, cams: BagCameras) -> GroundTruth:
    """Re-key a ground-truth file by the bag's camera names (matching names or frame ids)."""
    out = []
    for c in cams.cameras:
        try:
            g = gt.camera(c.name)
        except KeyError:
            g = gt.camera(c.frame_id)
        out.append(GroundTruthCamera(c.name, c.frame_id, g.T_cam_from_ref, g.T_base_cam, g.K, g.width, g.height))
    ref = gt.camera(gt.reference)
    ref_name = next(c.name for c in cams.cameras if c.frame_id == ref.frame_id or c.name == ref.name)
    if ref_name != cams.reference:  # re-express relative to the configured reference
        E_ref = next(o.T_cam_from_ref for o in out if o.name == cams.reference)
        out = [replace(o, T_cam_from_ref=o.T_cam_from_ref @ np.linalg.inv(E_ref)) for o in out]
    return GroundTruth(cams.reference, tuple(out))


def _error_postfix(snap: Snapshot, gt: GroundTruth | None, reference: str) -> dict:
    post = {'stage': snap.stage, 'loss': f'{snap.losses.get("total", float("nan")):.4f}'}
    if gt is not None:
        t, r = mean_errors(extrinsic_errors(snap.extrinsics, gt.extrinsics(), reference))
        post.update(err_m=f'{t:.3f}', err_deg=f'{r:.2f}')
    return post


def describe_rotation_fit(fit: dict[str, dict]) -> str:
    """Stage 2's guard, one line per camera."""
    lines = ['stage 2 check of the ego-motion (rotation residual vs reference ego-rotation; direction of travel):']
    first = next(iter(fit.values()), {})
    if first.get('yaw_gain') is not None:
        lines.append(f'  the pose net follows {first["yaw_gain"]:.2f} of the odometry\'s turning '
                     f'({first["odometry_rotation_deg"]:.3f} deg/frame)')
    for name, v in fit.items():
        verdict = f'KEPT START: {v["reason"]}' if v['kept_start'] else 'accepted'
        lines.append(f'  {name:<14} rotation {v["rotation_residual_deg"]:.3f} deg ({v["rotation_residual_ratio"]:.2f}x)'
                     f'  direction {v["direction_residual_deg"]:.2f} deg  {verdict}')
        if 'rotation_std_floor_deg' in v:  # (checkpoints of earlier versions lack it)
            std = v['rotation_std_floor_deg']
            lines.append(f'  {"":<14} the data limit (1 sigma) pitch {std["pitch"]:.3f} / yaw {std["yaw"]:.3f} / roll '
                         f'{std["roll"]:.3f} deg' + (f'; UNDETERMINED: {", ".join(v["undetermined"])}'
                                                     if v['undetermined'] else ''))
        if 'position_std_motion_m' in v:  # what the motion alone says of the camera's position
            std = v['position_std_motion_m']
            lines.append(f'  {"":<14} its position from the motion alone (1 sigma) '
                         + ' / '.join(f'{a} ' + ('-' if a in v['position_undetermined'] else f'{m:.3f}')
                                      for a, m in std.items()) + ' m'
                         + (f'; open along {", ".join(v["position_undetermined"])} (an overlap with another '
                            'camera determines it)' if v['position_undetermined'] else ''))
        if v.get('change_fit_kept_deg'):  # the MAP update: of the fit's change, what was kept
            change = v['change_fit_kept_deg']
            lines.append(f'  {"":<14} change fitted -> kept (deg): '
                         + ', '.join(f'{a} {f:+.3f} -> {k:+.3f}' for a, (f, k) in change.items())
                         + f'  (start known to {v["prior_sigma_deg"]:g} deg)')
    return '\n'.join(lines)


def choose_prior(ing: IngestedBag, names: list[str], use_prior: bool) -> dict[str, np.ndarray] | None:
    """ingest.prior_file when set, else the bag's /tf_static (unless ``use_prior`` is false)."""
    if ing.cfg.ingest.prior_file:
        prior, missing = load_prior(ing.cfg.ingest.prior_file, ing.cfg.reference_name, names)
        print(describe_prior(ing.cfg.ingest.prior_file, missing), file=sys.stderr)
        return prior
    return ing.cams.prior_extrinsics() if use_prior else None


def calibrate(bag: str | Path | list, cfg: Config, out_dir: str | Path, ground_truth: str | Path | None = None,
              resume: bool = False, progress: bool = True, use_prior: bool = True) -> int:
    """The whole curriculum over one bag, or several drives of one rig (one sequence each);
    writes the results folder. Returns a process exit code. Launched by torchrun, each rank
    ingests and trains on its share of the drives, and rank 0 alone writes and prints; the other
    ranks log to <out>/logs/rank<N>.log."""
    bags = [Path(b) for b in bag] if isinstance(bag, list | tuple) else [Path(bag)]
    dist = from_environment(select_device(cfg.train.device))
    try:
        if dist.enabled:
            if len(bags) < dist.world_size:
                print(f'sesc calibrate: error: {dist.world_size} ranks for {len(bags)} drives: each rank needs '
                      'at least one drive', file=sys.stderr)
                return 2
            if not dist.is_main:
                logs = Path(out_dir) / 'logs'
                logs.mkdir(parents=True, exist_ok=True)
                sys.stdout = sys.stderr = open(logs / f'rank{dist.rank}.log', 'w', buffering=1)  # noqa: SIM115
        return _calibrate(bags, cfg, Path(out_dir), ground_truth, resume, progress and dist.is_main, use_prior, dist)
    finally:
        dist.close()


def _calibrate(bags: list[Path], cfg: Config, out_dir: Path, ground_truth: str | Path | None, resume: bool,
               progress: bool, use_prior: bool, dist: DistContext) -> int:
    mine = dist.share(list(range(len(bags))))  # indices of this rank's drives (its sequences)
    ings: dict[int, IngestedBag] = {}
    for q in mine:
        ings[q] = ingest_bag(bags[q], cfg, progress)
        print(describe_ingest(ings[q]), file=sys.stderr)
    ing = ings[mine[0]]
    names = [c.name for c in ing.cfg.cameras]
    mismatch = next((f'{bags[q]} has cameras {[c.name for c in other.cfg.cameras]}, {bags[mine[0]]} has {names}'
                     for q, other in ings.items() if [c.name for c in other.cfg.cameras] != names), '')
    if len({tuple(n) for n in dist.all_gather_objects(names)}) > 1 and not mismatch:  # (every rank gathers)
        mismatch = 'the ranks\' drives have different cameras'
    if dist.any(bool(mismatch)):  # every rank leaves here together (no rank waits in a collective)
        print(f'sesc calibrate: error: {mismatch or "another rank has other cameras"}: one rig per calibration',
              file=sys.stderr)
        return 2
    samples = [replace(s, sequence=q) for q, i in ings.items() for s in i.samples]
    if dist.any(not samples):
        print('sesc calibrate: error: no usable samples in the bag (see the drop counts above)', file=sys.stderr)
        return 3
    if len(bags) > 1:
        print(f'{len(bags)} sequences: ' + ('one shared rig plus a residual per sequence'
                                           if cfg.train.sequence_residuals else
                                           'one shared rig (train.sequence_residuals=true for per-bag residuals)')
              + (f', over {dist.world_size} ranks ({len(mine)} here)' if dist.enabled else ''), file=sys.stderr)
    gt_path = Path(ground_truth) if ground_truth else bags[0] / 'ground_truth.yaml'
    gt = None
    if ground_truth or gt_path.exists():
        gt = ground_truth_for(read_ground_truth(gt_path), ing.cams)
        print(f'ground truth: {gt_path}', file=sys.stderr)
    prior = choose_prior(ing, names, use_prior)
    if dist.enabled:  # every rank starts from rank 0's prior (its first drive's /tf_static)
        prior = dist.all_gather_objects(prior)[0]
    trainer = Trainer(ing.cfg, names, samples, prior=prior, checkpoint_dir=out_dir, sequences=len(bags), dist=dist)
    note = trainer.start_note()
    if note:
        print(note, file=sys.stderr)
    ckpt = out_dir / 'checkpoint.pt'
    if resume:
        if not ckpt.exists():
            print(f'sesc calibrate: error: --resume but {ckpt} does not exist', file=sys.stderr)
            return 2
        trainer.load_checkpoint(ckpt)
        print(f'resumed from {ckpt} at step {trainer.global_step} (stage {trainer.snapshot().stage})',
              file=sys.stderr)
    total = sum(s.settings.steps for s in trainer.stages)
    start_extrinsics = trainer.snapshot().extrinsics  # for overlay_before.png
    if gt is not None:
        print(format_table(extrinsic_errors(trainer.snapshot().extrinsics, gt.extrinsics(), ing.cfg.reference_name),
                           f'resumed (step {trainer.global_step})' if resume else 'start (prior)' if prior
                           else 'start (cameras.<name>.position, facing)' if trainer.from_positions
                           else 'start (zero / backward init)'), file=sys.stderr)
    bar = progress_bar(progress, total=total, initial=trainer.global_step, desc='calibrate', unit='step')
    if progress:
        trainer.notify = lambda message: tqdm.write(message, file=sys.stderr)
    t0 = time.perf_counter()
    interrupted, diverged = False, ''
    current = trainer.snapshot().stage_index
    curve: list[tuple] = []  # (step, seconds, stage, mean m, mean deg) against ground truth: time to accuracy
    budget = ing.cfg.train.stop_after_steps
    try:
        while not trainer.finished and not (budget and trainer.global_step >= budget):
            stage, cap = trainer.stage.name, trainer.stage.settings.steps
            trainer.step()
            snap = trainer.snapshot()
            if snap.stage_index == current and trainer.stage.settings.steps != cap:  # a fine-tune went on
                bar.total += trainer.stage.settings.steps - cap
                tqdm.write(f'stage {stage}: the pose net follows {trainer.finetune_gains[-1]:.2f} of the odometry\'s '
                           f'turning after {snap.stage_step} steps (below {ing.cfg.train.finetune_min_yaw_gain:g}): '
                           f'fine-tuning on to {trainer.stage.settings.steps}', file=sys.stderr)
            if gt is not None and (snap.global_step % CURVE_EVERY == 0 or snap.stage_index != current):
                curve.append(curve_point(snap, time.perf_counter() - t0, stage, gt, ing.cfg.reference_name))
            if snap.stage_index != current:  # a stage ended (its budget or its convergence test)
                bar.total = trainer.global_step + sum(s.settings.steps for s in trainer.stages[snap.stage_index:])
                end = trainer.stage_ends[-1]
                tqdm.write(f'stage {end["stage"]}: {end["steps"]} of {end["cap"]} steps, {end["reason"]}',
                           file=sys.stderr)
                if 'turn_alignment' in end:
                    tqdm.write(describe_turn_alignment(end['stage'], end['turn_alignment']), file=sys.stderr)
                if gt is not None:
                    errs = extrinsic_errors(snap.extrinsics, gt.extrinsics(), ing.cfg.reference_name)
                    tqdm.write(format_table(errs, f'after stage {trainer.stages[current].name} '
                                                  f'(step {snap.global_step})'), file=sys.stderr)
                if trainer.stages[current].full_batch_motion and trainer.rotation_fit:
                    tqdm.write(describe_rotation_fit(trainer.rotation_fit), file=sys.stderr)
                current = snap.stage_index
            bar.update(1)
            if trainer.global_step % 5 == 0 or snap.finished:
                bar.set_postfix(_error_postfix(snap, gt, ing.cfg.reference_name))
    except KeyboardInterrupt:
        interrupted = True
    except TrainingDivergedError as exc:  # the model holds the last good state: save it, then say so
        diverged = str(exc)
    finally:
        bar.close()
    trainer.save_checkpoint()
    snap = trainer.snapshot()
    # every drive's ingest figures, in drive order, from whichever rank read it
    per_drive: dict[int, tuple] = {}
    for part in dist.all_gather_objects({q: (i.stats.as_dict(), i.health.as_dict(), i.seconds)
                                         for q, i in ings.items()}):
        per_drive.update(part)
    stats_of = [per_drive[q] for q in range(len(bags))]
    data_used = {'bag': str(bags[0]) if len(bags) == 1 else [str(b) for b in bags],
                 'samples': int(dist.sum(len(samples))), 'samples_seen': int(dist.sum(snap.samples_seen)),
                 'ingest': stats_of[0][0] if len(bags) == 1 else [d[0] for d in stats_of],
                 'bag_health': stats_of[0][1] if len(bags) == 1 else [d[1] for d in stats_of],
                 'ingest_seconds': round(sum(d[2] for d in stats_of), 2),
                 'train_seconds': round(time.perf_counter() - t0, 1), 'steps': snap.global_step,
                 'uncertainty_seconds': trainer.uncertainty_seconds,
                 'stages': trainer.stage_ends, 'threads': torch.get_num_threads(),
                 'bad_steps': trainer.guard.faults.as_dict(), 'world_size': dist.world_size,
                 'translation_start': trainer.translation_starts()}
    if dist.enabled:
        data_used['drives_per_rank'] = [[str(b) for b in dist.share(bags, r)] for r in range(dist.world_size)]
    if dist.enabled:  # the ranks hold the same parameters: each says so in its own log
        print(f'rank {dist.rank} of {dist.world_size}: step {snap.global_step}, drives {mine}, parameters '
              f'{parameter_fingerprint(trainer.model)}', file=sys.stderr)
    if not dist.is_main:  # rank 0 writes the results and prints the summary
        return 4 if diverged else 130 if interrupted else 0
    if curve:
        data_used['time_to_accuracy'] = curve
    report = write_results(out_dir, snap, ing.cfg.cameras, ing.cfg.reference_name, prior, data_used, gt,
                           trainer.log_rows(), [s.name for s in trainer.stages], ing.cams.camera_info,
                           sequence_names=[str(b) for b in bags])
    write_overlays(out_dir, trainer.model, samples[len(samples) // 2], start_extrinsics, snap.extrinsics,
                   ing.cfg.cameras, trainer.device)
    if curve:
        plot_time_to_accuracy(out_dir / 'time_to_accuracy.png', {'sesc calibrate': {'curve': curve}},
                              f'{bags[0].name}: error against training time ({torch.get_num_threads()} threads)')
    if diverged:
        print(f'sesc calibrate: error: {diverged}; results of the last good state in {out_dir}', file=sys.stderr)
        return 4
    if interrupted:
        print(f'\ninterrupted at step {snap.global_step}; partial results in {out_dir}. '
              f'Continue with: sesc calibrate {" ".join(map(str, bags))} --out {out_dir} --resume', file=sys.stderr)
        return 130
    if not trainer.finished:
        print(f'stopped at step {snap.global_step} (train.stop_after_steps); continue with: sesc calibrate '
              f'{" ".join(map(str, bags))} --out {out_dir} --resume --set train.stop_after_steps=0', file=sys.stderr)
    if gt is not None:
        print(format_table(extrinsic_errors(snap.extrinsics, gt.extrinsics(), ing.cfg.reference_name),
                           f'final errors against ground truth ({snap.global_step} steps, '
                           f'{data_used["train_seconds"]:.0f} s)'))
    for q, E in enumerate(snap.sequence_extrinsics):  # each drive's own rig against its own ground truth
        path = bags[q] / 'ground_truth.yaml'
        if path.exists():
            cams = ings[q].cams if q in ings else _cameras_of(bags[q], cfg)  # a drive another rank read
            g = ground_truth_for(read_ground_truth(path), cams)
            print(format_table(extrinsic_errors(E, g.extrinsics(), ing.cfg.reference_name),
                               f'sequence {q} ({bags[q].name}): shared rig + its residual'))
    for name, e in report.get('intrinsics_vs_ground_truth', {}).items():
        print(f'{name:<14} focal error {e["camera_info_focal_error_pct"]:+.2f} % (CameraInfo) -> '
              f'{e["learned_focal_error_pct"]:+.2f} % (learned), principal point '
              f'{e["learned_principal_point_error_px"]:.2f} px off')
    table = format_uncertainty(snap.quality.final_uncertainty, 'the final estimate, 1 sigma per axis of the '
                               'reference camera (x right, y down, z forward; docs/benchmarks.md: how often it covers)')
    if table:
        print(table)
    print(f'converged: {snap.quality.converged} ({snap.quality.reason})')
    if not snap.quality.converged and snap.quality.reason.startswith(WARN_REASONS):
        print(f'sesc calibrate: warning: the data left part of the rig open: {snap.quality.reason}', file=sys.stderr)
    print(f'results: {out_dir}/calibration.yaml, calibration.urdf.xml, static_transforms.sh, report.json, '
          'convergence.png, overlay_before.png, overlay_after.png' + (', time_to_accuracy.png' if curve else ''))
    return 0


def _pretrain_fingerprint(bags: list[str], cfg: Config, steps: int) -> str:
    """A short hash of the bags (resolved paths), the steps and every setting but where it runs
    (threads, device)."""
    import hashlib
    import json
    from dataclasses import asdict

    what = {'bags': [str(Path(b).resolve()) for b in bags], 'steps': steps, 'model': asdict(cfg.model),
            'ingest': asdict(cfg.ingest),
            'train': {k: v for k, v in asdict(cfg.train).items() if k not in ('threads', 'device')}}
    return hashlib.sha256(json.dumps(what, sort_keys=True, default=str).encode()).hexdigest()[:16]


def pretrain(bags: list[str], cfg: Config, out: str | Path, steps: int, progress: bool = True) -> int:
    """Stage 1 (monodepth with velocity scaling) only, over one or more bags; saves the networks."""
    out = Path(out)
    # one resumable run per output file, and only for the bags and settings that made it: a second
    # pretraining into the same folder (another config, other bags) must not continue the first.
    # Checked before ingest: a refused run should not first decode every bag.
    state_dir = out.with_name(out.name + '.state')
    state, made_by = state_dir / 'checkpoint.pt', _pretrain_fingerprint(bags, cfg, steps)
    if state.exists():
        saved = (state_dir / 'made_by.txt').read_text().strip() if (state_dir / 'made_by.txt').exists() else ''
        if saved != made_by:
            print(f'sesc pretrain: error: {state_dir} holds a pretraining of other bags or settings; delete it '
                  'to start over, or choose another --out', file=sys.stderr)
            return 2
    samples: list[Sample] = []
    first: IngestedBag | None = None
    for bag in bags:
        ing = ingest_bag(bag, cfg, progress)
        print(describe_ingest(ing), file=sys.stderr)
        if first is None:
            first = ing
        elif [c.name for c in ing.cfg.cameras] != [c.name for c in first.cfg.cameras]:
            print(f'sesc pretrain: error: {bag} has other cameras than {bags[0]}', file=sys.stderr)
            return 2
        samples.extend(ing.samples)
    assert first is not None
    tcfg = replace(first.cfg.train, skip_stages=['rotation', 'extrinsics', 'end_to_end', 'polish'])
    tcfg.stages = dict(tcfg.stages)
    from .config import StageConfig
    over = tcfg.stages.get('monodepth', StageConfig('monodepth'))
    tcfg.stages['monodepth'] = replace(over, steps=steps)
    run_cfg = replace(first.cfg, train=tcfg)
    # the rig prior only sets where each camera's pose bias starts (its nominal direction of travel)
    trainer = Trainer(run_cfg, [c.name for c in run_cfg.cameras], samples, prior=first.cams.prior_extrinsics(),
                      checkpoint_dir=state_dir)
    state_dir.mkdir(parents=True, exist_ok=True)
    (state_dir / 'made_by.txt').write_text(made_by + '\n')
    if state.exists():
        trainer.load_checkpoint(state)
        print(f'resumed pretraining at step {trainer.global_step} from {state_dir}', file=sys.stderr)
    bar = progress_bar(progress, total=steps, initial=trainer.global_step, desc='pretrain (stage 1)', unit='step')
    try:
        while not trainer.finished:
            losses = trainer.step()
            bar.update(1)
            if trainer.global_step % 10 == 0:
                bar.set_postfix(loss=f'{losses["total"]:.4f}')
            if trainer.global_step % 250 == 0:
                trainer.save_networks(out)
    except KeyboardInterrupt:
        trainer.save_checkpoint()
        print(f'interrupted at step {trainer.global_step}; rerun the same command to continue', file=sys.stderr)
        return 130
    finally:
        bar.close()
    trainer.save_networks(out)
    print(f'wrote {out} ({trainer.global_step} steps over {len(samples)} samples)')
    return 0
