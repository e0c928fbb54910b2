"""Progress bars on stderr: live on a terminal, a line every 15 s in logs and CI captures."""

from __future__ import annotations

import sys

from tqdm import tqdm


def progress_bar(enabled: bool = True, **kwargs) -> tqdm:
    """A tqdm bar on stderr; off a TTY it redraws at most every 15 s instead of on every update."""
    interactive = sys.stderr.isatty()
    return tqdm(disable=not enabled, file=sys.stderr, mininterval=0.1 if interactive else 15.0,
                dynamic_ncols=interactive, **kwargs)
