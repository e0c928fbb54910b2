"""`sesc`: one command-line tool with subcommands (simulate, calibrate, evaluate, ...)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

Handler = Callable[[argparse.Namespace], int]


DEMO_BAG = 'bags/ddad6_sample'
DEMO_CONFIG = 'config/ddad6.yaml'
# Stage lengths sized so that the demo finishes in about 10 minutes on 2 CPU cores; stage 1 starts
# from the shipped networks checkpoint (see docs/checkpoints.md for the command that trains it).
# The polish at 200 steps after stage 4 (session 17, once its step had become cheap): 0.1115 m /
# 0.462 deg -> 0.0997 m / 0.322 deg for 54 s more, 4 min 13 s in all (docs/benchmarks.md "Session 17").
DEMO_OVERRIDES = ['train.stages.monodepth.steps=150', 'train.stages.rotation.steps=600',
                  'train.stages.extrinsics.steps=450', 'train.stages.end_to_end.steps=150',
                  'train.stages.polish.steps=200',
                  # the sample bag is recorded at the training resolution: config/ddad6.yaml's 2x polish
                  # would run at 1x anyway (and say so)
                  'train.stages.polish.resolution=1',
                  # the reference release's bottom crop, not the default 0: the demo's 450-step stage 3
                  # leaves its rear cameras pitched, which the uncropped polish needs 400 steps to walk
                  # back (0.0520 m / 0.348 deg in 4 min 59 s) where the cropped one's 200 do (0.0875 m /
                  # 0.320 deg in 3 min 17 s): docs/benchmarks.md "Session 33"
                  'train.crop_bottom=0.25',
                  # the final uncertainty costs six cameras about 3 minutes on 2 cores (docs/benchmarks.md):
                  # more than the demo's stage 4; --set train.uncertainty_samples=32 turns it on
                  'train.uncertainty_samples=0']


def _demo(args: argparse.Namespace) -> int:
    from .calibrate import calibrate
    from .config import load_config, resolve_data_path

    bag = resolve_data_path(DEMO_BAG)
    cfg = load_config(resolve_data_path(DEMO_CONFIG), DEMO_OVERRIDES + args.set)
    print(f'sesc demo: calibrating the 6-camera sample bag {bag} (simulated, with ground truth);\n'
          f'  start: the bag\'s /tf_static nominal rig, perturbed by 3 deg / 0.10 m per camera\n'
          f'  config: {DEMO_CONFIG} + {" ".join(DEMO_OVERRIDES)}', file=sys.stderr)
    return calibrate(bag, cfg, args.out, None, False, not args.quiet)


def _simulate(args: argparse.Namespace) -> int:
    from .sim.rigs import RigError
    from .sim.simulate import SimConfig, simulate

    offsets: dict[str, float] = {}
    for item in args.stamp_offset_ms:
        name, _, ms = item.partition('=')
        try:
            offsets[name] = float(ms)
        except ValueError:
            print(f'sesc simulate: error: --stamp-offset-ms {item!r}: expected CAMERA=MS', file=sys.stderr)
            return 2
    cfg = SimConfig(rig=args.preset, width=args.width, height=args.height, seconds=args.seconds,
                    rate_hz=args.rate, trajectory=args.trajectory, seed=args.seed,
                    compressed=not args.raw, prior_noise_deg=args.prior_noise_deg,
                    prior_noise_m=args.prior_noise_m, focal_error=args.focal_error,
                    depth=args.depth, workers=args.workers,
                    noise_std=args.noise, stamp_jitter_ms=args.jitter_ms, speed_noise_std=args.speed_noise,
                    speed_bias=args.speed_bias, parked_cars=not args.no_parked_cars, storage=args.storage,
                    stamp_offset_ms=offsets)
    try:
        out = simulate(cfg, Path(args.out), progress=not args.quiet, overwrite=args.overwrite)
    except (RigError, ValueError, FileExistsError) as exc:
        print(f'sesc simulate: error: {exc}', file=sys.stderr)
        return 2
    print(f'wrote {out} (ground truth: {out / "ground_truth.yaml"})')
    return 0


def _load_cfg(args: argparse.Namespace):
    from .config import load_config

    cfg = load_config(args.config, args.set)
    if getattr(args, 'no_prior', False):  # no /tf_static at all: neither the start nor the lever arms
        cfg.ingest.use_prior = False
    return cfg


def _calibrate(args: argparse.Namespace) -> int:
    from .calibrate import calibrate

    cfg = _load_cfg(args)
    if args.prior:
        cfg.ingest.prior_file = args.prior
    cfg.ingest.strict = cfg.ingest.strict or args.strict
    return calibrate(args.bag, cfg, args.out, args.ground_truth, args.resume, not args.quiet,
                     use_prior=not args.no_prior)


def _inspect(args: argparse.Namespace) -> int:
    from .calibrate import describe_ingest, ingest_bag

    cfg = _load_cfg(args)
    cfg.ingest.strict = cfg.ingest.strict or args.strict
    ing = ingest_bag(args.bag, cfg, not args.quiet)
    print(f'{args.bag}: {ing.health.messages} messages'
          + (' (damaged: see above)' if ing.health.damaged else ' (intact)'))
    print('cameras: ' + ', '.join(f'{c.name} ({c.image_topic})' for c in ing.cfg.cameras)
          + f'; reference {ing.cfg.reference_name}')
    print(describe_ingest(ing))
    return 0


def _pretrain(args: argparse.Namespace) -> int:
    from .calibrate import pretrain

    return pretrain(args.bags, _load_cfg(args), args.out, args.steps, not args.quiet)


def _evaluate(args: argparse.Namespace) -> int:
    from .outputs.groundtruth import read_ground_truth
    from .outputs.results import evaluate_table

    table, _ = evaluate_table(Path(args.result), read_ground_truth(Path(args.ground_truth)))
    print(table)
    return 0


def _convert(args: argparse.Namespace) -> int:
    from .datasets.kitti import convert_kitti

    out = convert_kitti(args.drive_dir, args.out_bag)
    print(f'wrote {out} (ground truth: {out / "ground_truth.yaml"})')
    return 0


def _bench(args: argparse.Namespace) -> int:
    if args.what == 'render':
        from .bench.render import bench_render

        bench_render()
        return 0
    if args.what == 'load':
        from .bench.load import bench_load

        spec = {'rate_hz': args.rate if args.rate != 1.0 else 10.0, 'seconds': args.seconds,
                'width': args.width, 'height': args.height, 'odom_rate_hz': args.odom_rate}
        result = bench_load(args.config or 'config/ddad6.yaml', args.set, spec)
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=2))
        return 0 if not result['trainer_error'] else 1
    if not args.bag:
        print('sesc bench: error: BAG is required for ingest, step, accuracy, node, scale and alongtrack',
              file=sys.stderr)
        return 2
    cfg = _load_cfg(args)
    if args.what == 'ingest':
        from .bench.ingest import bench_ingest

        bench_ingest(args.bag, cfg)
        return 0
    if args.what == 'step':
        from .bench.step import bench_step

        result = bench_step(args.bag, cfg, steps=args.steps, profile=args.profile, warm=args.warm)
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=2))
        return 0
    if args.what == 'scale':
        from .bench.scale import bench_scale

        result = bench_scale(args.bag, cfg, args.checkpoint)
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=2, default=float))
        return 0
    if args.what == 'alongtrack':
        from .bench.alongtrack import bench_alongtrack

        result = bench_alongtrack(args.bag, cfg, args.checkpoint)
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=2, default=float))
        return 0
    if args.what == 'node':
        from .bench.node import bench_node

        result = bench_node(args.bag, args.config, args.set, rate=args.rate, use_prior=not args.no_prior)
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=2))
        return 0 if not result['trainer_error'] else 1
    from .bench.accuracy import bench_accuracy

    results = bench_accuracy(args.bag, cfg, use_prior=not args.no_prior, ablations=not args.no_ablations,
                             depth=args.depth, plot=args.plot)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))
    return 0


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--config', default=None, help='YAML config (plain or calibrator: ros__parameters: layout)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help='override a config value, e.g. --set train.threads=2 (repeatable)')
    p.add_argument('--quiet', action='store_true', help='no progress bars')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='sesc', description=__doc__)
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    demo = sub.add_parser('demo', help='calibrate the bundled sample bag and print errors vs ground truth')
    demo.add_argument('--out', default='results/demo')
    demo.add_argument('--set', action='append', default=[], metavar='KEY=VALUE')
    demo.add_argument('--quiet', action='store_true')
    demo.set_defaults(handler=_demo)

    sim = sub.add_parser('simulate', help='render a synthetic drive into a rosbag2 MCAP bag with ground truth')
    sim.add_argument('--preset', default='ddad6', help='rig preset (ddad6, stereo) or a rig YAML file')
    sim.add_argument('--out', required=True, help='output bag folder (rosbag2); ground_truth.yaml goes inside')
    sim.add_argument('--seconds', type=float, default=20.0)
    sim.add_argument('--rate', type=float, default=10.0, help='camera rate in Hz')
    sim.add_argument('--trajectory', default='urban', help='urban, highway, stops, reverse or turns_early')
    sim.add_argument('--seed', type=int, default=0)
    sim.add_argument('--width', type=int, default=None)
    sim.add_argument('--height', type=int, default=None)
    sim.add_argument('--raw', action='store_true', help='sensor_msgs/Image instead of CompressedImage (jpeg)')
    sim.add_argument('--prior-noise-deg', type=float, default=0.0, help='perturb the /tf_static nominal rig')
    sim.add_argument('--prior-noise-m', type=float, default=0.0)
    sim.add_argument('--focal-error', type=float, default=0.0,
                     help='CameraInfo focal lengths off by up to this fraction per camera '
                          '(the true K stays in ground_truth.yaml)')
    sim.add_argument('--noise', type=float, default=0.008, help='pixel noise std (fraction of full scale)')
    sim.add_argument('--jitter-ms', type=float, default=1.0, help='capture time jitter between cameras')
    sim.add_argument('--stamp-offset-ms', action='append', default=[], metavar='CAMERA=MS',
                     help='that camera captures (and stamps) every frame MS later than the rig\'s nominal '
                          'instant: cameras triggered one after another (repeatable)')
    sim.add_argument('--speed-noise', type=float, default=0.02, help='odometry speed noise std (m/s)')
    sim.add_argument('--speed-bias', type=float, default=0.0, help='odometry speed bias (m/s)')
    sim.add_argument('--no-parked-cars', action='store_true')
    sim.add_argument('--depth', action='store_true', help='also write ground-truth depth maps (depth.npz)')
    sim.add_argument('--workers', type=int, default=0, help='render processes (0: up to 2)')
    sim.add_argument('--storage', default='mcap', help='rosbag2 storage: mcap (default) or sqlite3')
    sim.add_argument('--overwrite', action='store_true')
    sim.add_argument('--quiet', action='store_true', help='no progress bar')
    sim.set_defaults(handler=_simulate)

    cal = sub.add_parser('calibrate', help='run the SESC curriculum over a recorded bag; write a results folder')
    cal.add_argument('bag', nargs='+', help='rosbag2 folder (MCAP or sqlite3), .mcap file or ROS 1 .bag; several '
                     'drives of one rig calibrate one shared rig (+ per-bag residuals: train.sequence_residuals)')
    cal.add_argument('--out', default='results', help='results folder (checkpoints go there too)')
    cal.add_argument('--ground-truth', default=None,
                     help='ground-truth YAML (default: <bag>/ground_truth.yaml when it exists)')
    cal.add_argument('--resume', action='store_true', help='continue from <out>/checkpoint.pt')
    cal.add_argument('--no-prior', action='store_true',
                     help='ignore /tf_static (start and lever arms): start from cameras.<name>.position '
                     'where given, else zero translation, facing from cameras.<name>.backward')
    cal.add_argument('--strict', action='store_true',
                     help='refuse a damaged bag (truncated, corrupt chunks, stale metadata) instead of '
                          'calibrating from the messages it still holds')
    cal.add_argument('--prior', default=None, metavar='CALIBRATION',
                     help='start from a saved calibration.yaml or results folder (ingest.prior_file)')
    _add_config_args(cal)
    cal.set_defaults(handler=_calibrate)

    ins = sub.add_parser('inspect', help='what a bag holds and what ingest makes of it: damage recovered, '
                                         'cameras, training samples, drop counts')
    ins.add_argument('bag')
    ins.add_argument('--strict', action='store_true', help='refuse a damaged bag instead of recovering')
    _add_config_args(ins)
    ins.set_defaults(handler=_inspect)

    pre = sub.add_parser('pretrain', help='stage 1 only (depth + pose networks) over bags; save the networks')
    pre.add_argument('bags', nargs='+')
    pre.add_argument('--out', required=True, help='networks checkpoint to write (.pt)')
    pre.add_argument('--steps', type=int, default=3000)
    _add_config_args(pre)
    pre.set_defaults(handler=_pretrain)

    ev = sub.add_parser('evaluate', help='per-camera errors of a result against a ground-truth file')
    ev.add_argument('result', help='calibration.yaml or a results folder')
    ev.add_argument('ground_truth', help='ground-truth YAML (format sesc_ground_truth/1)')
    ev.set_defaults(handler=_evaluate)

    conv = sub.add_parser('convert', help='convert a dataset to a rosbag2 MCAP bag with ground truth')
    conv.add_argument('format', choices=['kitti'], help='kitti: KITTI raw drive (rectified image_02/03 + OXTS)')
    conv.add_argument('drive_dir', help='e.g. 2011_09_26/2011_09_26_drive_0023_sync')
    conv.add_argument('out_bag')
    conv.set_defaults(handler=_convert)

    b = sub.add_parser('bench', help='measurements: render / ingest speed, accuracy per stage with ablations')
    b.add_argument('what', choices=['render', 'ingest', 'step', 'accuracy', 'node', 'load', 'scale',
                                    'alongtrack'])
    b.add_argument('--rate', type=float, default=1.0,
                   help='node: playback rate (1 = as recorded); load: camera rate in Hz (default 10)')
    b.add_argument('--seconds', type=float, default=30.0, help='load: how long the publisher runs')
    b.add_argument('--width', type=int, default=640, help='load: published image width')
    b.add_argument('--height', type=int, default=384, help='load: published image height')
    b.add_argument('--odom-rate', type=float, default=100.0, help='load: odometry rate in Hz')
    b.add_argument('bag', nargs='?', default=None)
    b.add_argument('--no-prior', action='store_true')
    b.add_argument('--no-ablations', action='store_true')
    b.add_argument('--depth', action='store_true', help='also depth metrics, SESC vs SESC-dagger (needs depth.npz)')
    b.add_argument('--json', default=None, help='write all figures to this JSON file')
    b.add_argument('--checkpoint', default=None,
                   help='scale, alongtrack: networks of a results folder (its checkpoint.pt)')
    b.add_argument('--plot', default=None, help='accuracy: write the error-against-time plot (PNG) here')
    b.add_argument('--steps', type=int, default=25, help='step: timed steps per stage')
    b.add_argument('--warm', action='store_true',
                   help="step: fill the per-sample caches first (frozen nets' outputs, the identity reprojection), "
                        'as a stage sees them once it has drawn every sample')
    b.add_argument('--profile', action='store_true',
                   help='step: also a torch.profiler breakdown (forward / losses / backward / optimiser, top ops)')
    _add_config_args(b)
    b.set_defaults(handler=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler = args.handler
    from .config import ConfigError
    from .ingest.bag_source import BagError

    try:
        return handler(args)
    except (ConfigError, BagError, FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f'sesc {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
