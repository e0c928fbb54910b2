"""The final estimate's per-camera, per-axis 1-sigma as a table a person reads after a calibration."""

from __future__ import annotations

ROTATION_AXES = ('pitch', 'yaw', 'roll')
POSITION_AXES = ('x', 'y', 'z')


def format_uncertainty(final: dict[str, dict], title: str = '') -> str:
    """Per camera: rotation 1-sigma about the reference camera's x / y / z (pitch / yaw / roll, deg)
    and position 1-sigma along them (mm); empty without an uncertainty."""
    if not final:
        return ''
    w = max([len(n) for n in final] + [7])
    lines = [title] if title else []
    lines.append(f'{"camera":<{w}}  {"rot 1-sigma pitch / yaw / roll [deg]":>38}  {"pos 1-sigma x / y / z [mm]":>28}')
    for name, v in final.items():
        rot = ' / '.join(f'{v["rotation_std_deg"][a]:8.3f}' for a in ROTATION_AXES)
        pos = ' / '.join(f'{1000 * v["position_std_m"][a]:7.1f}' for a in POSITION_AXES)
        lines.append(f'{name:<{w}}  {rot:>38}  {pos:>28}')
    return '\n'.join(lines)
