"""Step times of two checkouts (stages 3 and 4 unless told), each in its own process, taking turns.

    git worktree add ../old 15485a0   # the commit before issue 19
    .venv/bin/python scripts/step_against_old.py ../old . bags/ddad6_sample config/ddad6.yaml \
        [--rounds 8] [--steps 5] [--warm 10] [--stages extrinsics,end_to_end] [--fill-caches]
        [--new-set KEY=VALUE ...]

`sesc bench step` run once per checkout reads 25 steps of each stage minutes apart, and on a shared
machine the drift between two such runs is as large as the effect (docs/benchmarks.md "Session 28").
Here one worker process per checkout holds its trainer, and the workers take turns ``--steps`` steps
at a time (one runs while the other waits), so that the drift falls on both alike; the figure is the
median turn. Each worker imports its own checkout's package alone, with that checkout's config file
(the same path in each) and defaults: its thread count, and for this tree its glibc malloc setting.
Two layouts are known: this tree's (``sesc_ros.bench.step.single_stage_trainer``) and the old one of
15485a0 (``sesc_ros.trainer.Trainer`` set up as its own ``sesc bench step`` did).
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from run_checkout import use_checkout  # (scripts/, this script's folder)

STAGES = ('extrinsics', 'end_to_end')


def _trainer(root: Path, bag: str, config: Path, stage: str, steps: int, overrides: list[str]):
    use_checkout(str(root))
    import sesc_ros
    if not sesc_ros.__file__.startswith(str(root)):
        raise SystemExit(f'imported {sesc_ros.__file__}, not {root}')
    from sesc_ros.calibrate import ingest_bag  # (both layouts)
    from sesc_ros.config import load_config
    cfg = load_config(str(config), overrides) if overrides else load_config(str(config))
    ing = ingest_bag(bag, cfg, progress=False)
    if (root / 'sesc_ros' / 'bench' / 'step.py').exists():
        from sesc_ros.bench.step import single_stage_trainer
        return single_stage_trainer(ing, stage, steps)
    STAGE_NAMES = importlib.import_module('sesc_ros.curriculum').STAGE_NAMES  # modules of 15485a0's layout
    Trainer = importlib.import_module('sesc_ros.trainer').Trainer
    run_cfg = replace(ing.cfg, train=replace(ing.cfg.train, skip_stages=[s for s in STAGE_NAMES if s != stage],
                                             checkpoint_every=0, stage2_guard=False))
    trainer = Trainer(run_cfg, [c.name for c in ing.cfg.cameras], ing.samples, prior=ing.cams.prior_extrinsics())
    trainer.stages[0] = replace(trainer.stages[0], settings=replace(trainer.stages[0].settings, steps=steps))
    return trainer


def worker(root: Path, bag: str, config: str, stage: str, steps: int, warm: int, fill: bool,
           overrides: list[str]) -> None:
    """Set up, warm up, say 'ready'; then answer each 'run K' line with the seconds of K steps."""
    root = root.resolve()
    trainer = _trainer(root, bag, root / config, stage, steps, overrides)
    import torch
    if fill and hasattr(trainer, 'fill_caches'):  # a tree without per-sample caches has nothing to fill
        trainer.fill_caches()
    for _ in range(warm):
        trainer.step()
    print(f'ready {torch.get_num_threads()}', flush=True)
    for line in sys.stdin:
        k = int(line.split()[1])
        t0 = time.perf_counter()
        for _ in range(k):
            trainer.step()
        print(f'{time.perf_counter() - t0:.6f}', flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('old', type=Path)
    ap.add_argument('new', type=Path)
    ap.add_argument('bag')
    ap.add_argument('config', help='a config path inside each checkout (each reads its own)')
    ap.add_argument('--rounds', type=int, default=8)
    ap.add_argument('--steps', type=int, default=5, help='steps per turn')
    ap.add_argument('--warm', type=int, default=10, help='untimed steps of each trainer first')
    ap.add_argument('--stages', default=','.join(STAGES), help='comma-separated (15485a0 has no polish)')
    ap.add_argument('--fill-caches', action='store_true',
                    help="fill each tree's per-sample caches first (a tree that has them): the steady state of a "
                         "calibration's stage, whose samples were all drawn before (stage 4 follows stage 3's 1200 "
                         "steps over about 200 samples)")
    ap.add_argument('--new-set', action='append', default=[], metavar='KEY=VALUE',
                    help="a config override for the new tree alone, e.g. the old tree's loss where a default "
                         'changed since (--new-set train.crop_bottom=0.25)')
    ap.add_argument('--set', action='append', default=[], help=argparse.SUPPRESS)  # (a worker's overrides)
    ap.add_argument('--worker', metavar='STAGE', help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.old, args.bag, args.config, args.worker, args.warm + args.rounds * args.steps + 5, args.warm,
               args.fill_caches, args.set)
        return
    for stage in args.stages.split(','):
        procs, threads = {}, {}
        for name, root in (('old', args.old), ('new', args.new)):  # one set-up at a time
            procs[name] = subprocess.Popen(
                [sys.executable, __file__, str(root), str(root), args.bag, args.config, '--worker', stage,
                 '--rounds', str(args.rounds), '--steps', str(args.steps), '--warm', str(args.warm)]
                + (['--fill-caches'] if args.fill_caches else [])
                + [a for kv in (args.new_set if name == 'new' else []) for a in ('--set', kv)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            reply = procs[name].stdout.readline().split()
            if not reply or reply[0] != 'ready':
                raise SystemExit(f'{name} worker failed to start ({root})')
            threads[name] = reply[1]
        times: dict[str, list[float]] = {k: [] for k in procs}
        for r in range(args.rounds):
            for name in (('old', 'new') if r % 2 == 0 else ('new', 'old')):
                procs[name].stdin.write(f'run {args.steps}\n')
                procs[name].stdin.flush()
                times[name].append(float(procs[name].stdout.readline()) / args.steps)
        for p in procs.values():
            p.stdin.close()
            p.wait()
        med = {k: statistics.median(v) for k, v in times.items()}
        print(f'{stage:<11} old {med["old"]:.3f} s/step ({threads["old"]} thread(s), turns '
              f'{min(times["old"]):.3f}-{max(times["old"]):.3f})  new {med["new"]:.3f} ({threads["new"]} '
              f'thread(s), {min(times["new"]):.3f}-{max(times["new"]):.3f})  ratio {med["old"] / med["new"]:.2f}x',
              flush=True)


if __name__ == '__main__':
    main()
