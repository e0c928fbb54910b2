"""Probe: a calibration whose stages 3-4 leave the pose-consistency translation term out.

    .venv/bin/python scripts/without_translation_term.py calibrate BAG --config CONFIG --out OUT

Everything else is the default run (stage 2 keeps its own translation term, the device of its
rotation fit). It asks how much of the along-track error of a run with a prior (issue 13) the
translation term brings: from no prior, before ``train.levers_from_estimate``, that term was off and
ddad6's along-track error was no larger than its lateral ones (docs/benchmarks.md, "Session 21").
"""

from __future__ import annotations

import sys

import sesc_ros.calibrate as calibrate
from sesc_ros.cli import main


class _WithoutTerm(calibrate.Trainer):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.model.pose_trans_weight = 0.0


if __name__ == '__main__':
    calibrate.Trainer = _WithoutTerm
    sys.exit(main(sys.argv[1:]))
