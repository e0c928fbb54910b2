"""The final estimate's per-camera, per-axis 1-sigma as a table a person reads after a calibration."""

from __future__ import annotations


def format_uncertainty(final: dict[str, dict], title: str = '') -> str:
    """Per camera: rotation 1-sigma about the reference camera's x / y / z (pitch / yaw / roll, deg)
    and position 1-sigma along them (mm); empty without an uncertainty."""
    if not final:
        return ''
    w = max([len(n) for n in final] + [7])
    lines = [title] if title else []
    lines.append(f'{"camera":<{w}}  {"rot 1-sigma pitch / yaw / roll [deg]":>38}  {"pos 1-sigma x / y / z [mm]":>28}')
    for name, v in final.items():
        rot = ' / '.join(f'{s:8.3f}' for s in v['rotation_std_deg'].values())  # pitch / yaw / roll
        pos = ' / '.join(f'{1000 * s:7.1f}' for s in v['position_std_m'].values())  # x / y / z
        lines.append(f'{name:<{w}}  {rot:>38}  {pos:>28}')
    return '\n'.join(lines)
