"""`sesc`: one command-line tool with subcommands (simulate, calibrate, evaluate, ...)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

Handler = Callable[[argparse.Namespace], int]


def _demo(args: argparse.Namespace) -> int:
    print('sesc demo: no calibration pipeline exists yet; nothing to demonstrate.', file=sys.stderr)
    return 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='sesc', description=__doc__)
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    demo = sub.add_parser('demo', help='calibrate the bundled sample bag and print errors vs ground truth')
    demo.set_defaults(handler=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler = args.handler
    return handler(args)


if __name__ == '__main__':
    sys.exit(main())
