"""What the final uncertainty's Newton step would do if applied: each finished run's error against
the truth, and the error of its estimate plus report.json's ``position_offset_m`` /
``rotation_offset_deg`` (the line-searched Newton step to the frozen objective's minimum).

    .venv/bin/python scripts/newton_step_applied.py RESULTS_DIR [RESULTS_DIR ...]

Needs runs with ground truth (a simulated bag). Centres: estimate minus truth in the reference
frame, plus the offset; rotations: the pose error's rotation vector minus the offset (``perturb``
turns ``T_{cam <- ref}`` by ``exp([w])``, so the camera's pose by ``-w``), small angles.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from sesc_ros.method.position_uncertainty import POSITION_AXES
from sesc_ros.method.rotation_uncertainty import AXES as ROTATION_AXES


def main() -> None:
    for folder in sys.argv[1:]:
        report = json.loads((Path(folder) / 'report.json').read_text())
        errors = {c['name']: c for c in report['errors_vs_ground_truth']['cameras']}
        before, after, rot_before, rot_after = [], [], [], []
        for cam in report['cameras']:
            u = cam.get('uncertainty', {})
            if 'position_offset_m' not in u:
                continue
            e = errors[cam['name']]
            err, off = np.array(e['position_error_m']), np.array([u['position_offset_m'][a] for a in POSITION_AXES])
            rot, w = np.array(e['rotation_error_deg']), np.array([u['rotation_offset_deg'][a] for a in ROTATION_AXES])
            before.append(err)
            after.append(err + off)
            rot_before.append(np.linalg.norm(rot))
            rot_after.append(np.linalg.norm(rot - w))
        if not before:
            print(f'{folder}: no Newton step in report.json')
            continue
        b, a = np.array(before), np.array(after)
        print(f'{folder}: centre {1000 * np.linalg.norm(b, axis=1).mean():.1f} -> '
              f'{1000 * np.linalg.norm(a, axis=1).mean():.1f} mm, rotation {np.mean(rot_before):.3f} -> '
              f'{np.mean(rot_after):.3f} deg, mean |x / y / z| {np.round(1000 * np.abs(b).mean(0), 1)} -> '
              f'{np.round(1000 * np.abs(a).mean(0), 1)} mm')


if __name__ == '__main__':
    main()
