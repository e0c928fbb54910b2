"""Shared helpers of the live-node tests: the tiny model and curriculum, waiting, latched QoS."""

from __future__ import annotations

import time
from pathlib import Path

from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from sesc_ros.bench.node import node_parameters

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / 'bags' / 'ddad6_sample'  # the bundled bag: 6 cameras, 20 s, two full stops
FRAMES = {n: f'cam_{n}' for n in ('front', 'front_left', 'front_right', 'back_left', 'back_right', 'back')}
# tiny networks trained from scratch (the shipped networks are for 96x160)
TINY = ['model.height=64', 'model.width=96', 'model.encoder_channels=[8,8,8,8,8]',
        'model.decoder_channels=[8,8,8,8,8]', 'model.scales=1', 'train.init_checkpoint=',
        'train.checkpoint_every=0']
LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def node_params(overrides: list[str]) -> list[Parameter]:
    """The shipped ddad6 config with the tiny model and ``overrides`` (dotted key=value)."""
    return [Parameter(k, value=v) for k, v in node_parameters(str(ROOT / 'config' / 'ddad6.yaml'),
                                                              TINY + overrides)]


def wait_for(cond, timeout: float, poll=None) -> bool:
    """Poll ``cond`` (calling ``poll`` between tries, e.g. an executor's spin_once) until true or timeout."""
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        if poll is not None:
            poll()
        else:
            time.sleep(0.05)
    return cond()
