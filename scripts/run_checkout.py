"""Run `sesc` (or a Python script) from another checkout of sesc_ros with this venv's packages.

For old-vs-new benchmarks measured back to back: ``git worktree add ../old <rev>`` then

    .venv/bin/python scripts/run_checkout.py ../old sesc bench step bags/ddad6_sample --config config/ddad6.yaml

The venv's editable install of this checkout is found before PYTHONPATH (its import finder sits
on sys.meta_path), so PYTHONPATH alone silently runs this checkout's code; this drops that finder.
"""

import runpy
import sys
from pathlib import Path


def use_checkout(root: str) -> None:
    """Make ``import sesc_ros`` load the package of the checkout at ``root`` (an absolute path)."""
    sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in f'{getattr(f, "__name__", "")}{f!r}'.lower()]
    sys.path.insert(0, root)


def main() -> int:
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    root = str(Path(sys.argv[1]).resolve())
    use_checkout(root)
    argv = sys.argv[2:]
    if argv[0].endswith('.py'):
        sys.argv = argv
        runpy.run_path(argv[0], run_name='__main__')
        return 0
    import sesc_ros.cli

    if not sesc_ros.cli.__file__.startswith(root):
        print(f'run_checkout: imported {sesc_ros.cli.__file__}, not {root}', file=sys.stderr)
        return 2
    print(f'[run_checkout] sesc_ros from {Path(sesc_ros.cli.__file__).parent}', file=sys.stderr)
    return sesc_ros.cli.main(argv[1:])


if __name__ == '__main__':
    sys.exit(main())
