"""`sesc`: one command-line tool with subcommands (simulate, calibrate, evaluate, ...)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

Handler = Callable[[argparse.Namespace], int]


def _demo(args: argparse.Namespace) -> int:
    print('sesc demo: no calibration pipeline exists yet; nothing to demonstrate.', file=sys.stderr)
    return 2


def _simulate(args: argparse.Namespace) -> int:
    from .sim.rigs import RigError
    from .sim.simulate import SimConfig, simulate

    cfg = SimConfig(rig=args.preset, width=args.width, height=args.height, seconds=args.seconds,
                    rate_hz=args.rate, trajectory=args.trajectory, seed=args.seed,
                    compressed=not args.raw, prior_noise_deg=args.prior_noise_deg,
                    prior_noise_m=args.prior_noise_m, depth=args.depth, workers=args.workers,
                    noise_std=args.noise, stamp_jitter_ms=args.jitter_ms, speed_noise_std=args.speed_noise,
                    speed_bias=args.speed_bias, parked_cars=not args.no_parked_cars)
    try:
        out = simulate(cfg, Path(args.out), progress=not args.quiet, overwrite=args.overwrite)
    except (RigError, ValueError, FileExistsError) as exc:
        print(f'sesc simulate: error: {exc}', file=sys.stderr)
        return 2
    print(f'wrote {out} (ground truth: {out / "ground_truth.yaml"})')
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='sesc', description=__doc__)
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    demo = sub.add_parser('demo', help='calibrate the bundled sample bag and print errors vs ground truth')
    demo.set_defaults(handler=_demo)

    sim = sub.add_parser('simulate', help='render a synthetic drive into a rosbag2 MCAP bag with ground truth')
    sim.add_argument('--preset', default='ddad6', help='rig preset (ddad6, stereo) or a rig YAML file')
    sim.add_argument('--out', required=True, help='output bag folder (rosbag2); ground_truth.yaml goes inside')
    sim.add_argument('--seconds', type=float, default=20.0)
    sim.add_argument('--rate', type=float, default=10.0, help='camera rate in Hz')
    sim.add_argument('--trajectory', default='urban', help='urban, highway, stops or reverse')
    sim.add_argument('--seed', type=int, default=0)
    sim.add_argument('--width', type=int, default=None)
    sim.add_argument('--height', type=int, default=None)
    sim.add_argument('--raw', action='store_true', help='sensor_msgs/Image instead of CompressedImage (jpeg)')
    sim.add_argument('--prior-noise-deg', type=float, default=0.0, help='perturb the /tf_static nominal rig')
    sim.add_argument('--prior-noise-m', type=float, default=0.0)
    sim.add_argument('--noise', type=float, default=0.008, help='pixel noise std (fraction of full scale)')
    sim.add_argument('--jitter-ms', type=float, default=1.0, help='capture time jitter between cameras')
    sim.add_argument('--speed-noise', type=float, default=0.02, help='odometry speed noise std (m/s)')
    sim.add_argument('--speed-bias', type=float, default=0.0, help='odometry speed bias (m/s)')
    sim.add_argument('--no-parked-cars', action='store_true')
    sim.add_argument('--depth', action='store_true', help='also write ground-truth depth maps (depth.npz)')
    sim.add_argument('--workers', type=int, default=0, help='render processes (0: up to 2)')
    sim.add_argument('--overwrite', action='store_true')
    sim.add_argument('--quiet', action='store_true', help='no progress bar')
    sim.set_defaults(handler=_simulate)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler = args.handler
    return handler(args)


if __name__ == '__main__':
    sys.exit(main())
