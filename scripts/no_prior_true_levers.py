"""Probe: a calibration from no prior whose velocity scaling has the true lever arms.

    .venv/bin/python scripts/no_prior_true_levers.py calibrate BAG --config CONFIG --out OUT [--term]

The start is the no-prior one (zero translations, rotations from the facing direction, hand-eye
after stage 2), but ingest takes each camera's lever arm from the bag's ``/tf_static``, and
``train.levers_from_estimate`` is off, so every camera's translation keeps its true length. The
pose-consistency translation term stays off as in a no-prior run, or with ``--term`` on. It separates
what the lengths are worth from what the term they allow is worth (docs/benchmarks.md, "Session 21").
"""

from __future__ import annotations

import sys

import sesc_ros.calibrate as calibrate
from sesc_ros.cli import main


def _probe(argv: list[str]) -> int:
    term = '--term' in argv
    argv = [a for a in argv if a != '--term'] + ['--set', 'train.levers_from_estimate=false']
    calibrate.choose_prior = lambda ing, names, use_prior: None  # /tf_static read for the lever arms only
    if term:
        base = calibrate.Trainer

        class WithTerm(base):
            def __init__(self, *args, **kwargs) -> None:
                super().__init__(*args, **kwargs)
                self.model.pose_trans_weight = self.cfg.train.pose_trans_weight

        calibrate.Trainer = WithTerm
    return main(argv)


if __name__ == '__main__':
    sys.exit(_probe(sys.argv[1:]))
