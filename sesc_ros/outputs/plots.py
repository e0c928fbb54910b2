"""Plots a person reads instead of a table: error against training time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path


def plot_time_to_accuracy(path: Path, results: dict, title: str) -> None:
    """Mean translation / rotation error against wall time, one line per variant, stage ends marked."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for label, r in results.items():
        c = np.array([(p[1], p[3], p[4]) for p in r['curve']], dtype=float)
        for ax, col in zip(axes, (1, 2), strict=True):
            # (an exact zero, a start at the truth, has no place on a log axis)
            line, = ax.semilogy(c[:, 0] / 60.0, np.maximum(c[:, col], 1e-9), label=label)
            ends = [p for p, q in zip(r['curve'], r['curve'][1:], strict=False) if p[2] != q[2]]
            ax.plot([p[1] / 60.0 for p in ends], [p[2 + col] for p in ends], 'o', color=line.get_color(), ms=4)
    axes[0].set_ylabel('mean translation error [m]')
    axes[1].set_ylabel('mean rotation error [deg]')
    axes[1].set_xlabel('wall time of training [min] (dots: stage ends)')
    axes[0].legend(fontsize=8)
    axes[0].set_title(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format='png')
    plt.close(fig)
