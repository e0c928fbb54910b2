"""Config <-> ROS 2 parameters: every Config field becomes a declared parameter (dotted name)
with a typed descriptor; cameras are ``cameras.names`` plus ``cameras.<name>.<field>``."""

from __future__ import annotations

import dataclasses
import typing

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..config import CameraConfig, Config, StageConfig, config_from_dict
from ..method.curriculum import STAGE_NAMES

# parameters that may change while the node runs; everything else needs a restart
DYNAMIC = {'node.publish_rate_hz', 'node.after_convergence'}

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_ARRAYS = {bool: Parameter.Type.BOOL_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
           float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}
_ARRAY_TYPES = {bool: ParameterType.PARAMETER_BOOL_ARRAY, int: ParameterType.PARAMETER_INTEGER_ARRAY,
                float: ParameterType.PARAMETER_DOUBLE_ARRAY, str: ParameterType.PARAMETER_STRING_ARRAY}


def _leaf_fields(cls: type, prefix: str) -> list[tuple[str, type, object]]:
    """(dotted name, python type, default) for the scalar and list fields of a dataclass tree."""
    out = []
    hints = typing.get_type_hints(cls)
    default = cls()
    for f in dataclasses.fields(cls):
        tp, value, name = hints[f.name], getattr(default, f.name), f'{prefix}{f.name}'
        if f.name in ('cameras', 'stages'):
            continue
        if dataclasses.is_dataclass(tp):
            out += _leaf_fields(tp, name + '.')
        else:
            out.append((name, tp, value))
    return out


def _declare(node: Node, name: str, tp: type, value: object, description: str) -> object:
    read_only = name not in DYNAMIC
    if typing.get_origin(tp) is list:
        (item,) = typing.get_args(tp)
        desc = ParameterDescriptor(description=description, type=_ARRAY_TYPES[item], read_only=read_only)
        default = value if value else _ARRAYS[item]
        got = node.declare_parameter(name, default, desc).value
        return list(got) if got is not None else []
    desc = ParameterDescriptor(description=description, type=_TYPES[tp], read_only=read_only)
    return node.declare_parameter(name, value, desc).value


def float_fields() -> set[str]:
    """Dotted names of the float parameters, with ``*`` for a camera name (a YAML ``30`` is an int,
    which rclpy refuses for a double parameter)."""
    names = {n for n, tp, _ in _leaf_fields(Config, '') if tp is float}
    names |= {n for stage in STAGE_NAMES for n, tp, _ in _leaf_fields(StageConfig, f'train.stages.{stage}.')
              if tp is float}
    return names | {n for n, tp, _ in _leaf_fields(CameraConfig, 'cameras.*.') if tp is float}


def declare_config(node: Node) -> Config:
    """Declare every parameter (defaults from Config) and build the Config from their values."""
    data: dict = {}

    def put(dotted: str, value: object) -> None:
        cur = data
        parts = dotted.split('.')
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = value

    for name, tp, value in _leaf_fields(Config, ''):
        put(name, _declare(node, name, tp, value, f'sesc_ros config {name} (see sesc_ros/config.py)'))
    for stage in STAGE_NAMES:
        for name, tp, value in _leaf_fields(StageConfig, f'train.stages.{stage}.'):
            if name.endswith('.name'):
                continue
            got = _declare(node, name, tp, value, f'curriculum override for stage {stage} (0: table default)')
            if got:
                put(name, got)
    names = _declare(node, 'cameras.names', list[str], [], 'camera names; the first is the reference unless '
                     '`reference` says otherwise')
    cams = []
    for cam in names:
        entry = {'name': cam}
        for name, tp, value in _leaf_fields(CameraConfig, f'cameras.{cam}.'):
            key = name.rsplit('.', 1)[1]
            if key != 'name':
                entry[key] = _declare(node, name, tp, value, f'camera {cam}: {key}')
        cams.append(entry)
    data['cameras'] = cams
    return config_from_dict(data)
