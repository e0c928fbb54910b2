"""The live node's sample buffer: bounded, and under a flood of straight driving it keeps the turns."""

import dataclasses
import threading

import numpy as np
import pytest
from conftest import dummy_sample

from sesc_ros.ingest.sample_buffer import SampleBuffer, sample_bin


def _drive(n_turning: int, n_straight: int):
    """A drive that turns first (left and right, 0.3 rad/s) and then runs straight at 25 m/s."""
    base = dummy_sample(2, height=16, width=16)
    turning = [dataclasses.replace(base, stamp_ns=i, speed=9.0, yaw_rate=0.3 * (-1) ** i) for i in range(n_turning)]
    straight = [dataclasses.replace(base, stamp_ns=n_turning + i, speed=25.0, yaw_rate=0.0)
                for i in range(n_straight)]
    return base.nbytes, turning + straight


def test_informative_buffer_keeps_the_turns_that_fifo_flushes():
    size, drive = _drive(40, 2000)
    keep = SampleBuffer(100 * size)
    fifo = SampleBuffer(100 * size, policy='fifo')
    for s in drive:
        keep.append(s)
        fifo.append(s)
    for buf in (keep, fifo):
        assert len(buf) == 100 and buf.nbytes <= 100 * size and buf.evicted == len(drive) - 100
    assert not any(fifo[i].yaw_rate for i in range(len(fifo)))  # FIFO: only the straight tail is left
    held = [keep[i] for i in range(len(keep))]
    turning = [s for s in held if s.yaw_rate]
    assert len(turning) == 40  # every turn kept: the two turning bins never became the fullest
    assert {s.yaw_rate > 0 for s in turning} == {True, False}
    straight = sorted(s.stamp_ns for s in held if not s.yaw_rate)
    assert straight == list(range(len(drive) - 60, len(drive)))  # the straight bin refreshes oldest-first


def test_fullest_bin_gives_way_so_each_kind_of_driving_keeps_a_share():
    base = dummy_sample(2, height=16, width=16)
    rng = np.random.default_rng(0)
    buf = SampleBuffer(60 * base.nbytes)
    kinds = [(0.0, 25.0)] * 10 + [(0.3, 9.0), (-0.3, 9.0), (0.0, 6.0)]
    for i in range(3000):
        w, v = kinds[rng.integers(len(kinds))]
        buf.append(dataclasses.replace(base, stamp_ns=i, yaw_rate=w, speed=v))
    counts = buf.bins()
    assert sum(counts.values()) == len(buf) == 60 and len(counts) == 4
    assert max(counts.values()) - min(counts.values()) <= 1  # the flood no longer dominates
    assert counts[sample_bin(dataclasses.replace(base, yaw_rate=0.0, speed=25.0))] <= 16


def test_buffer_is_safe_under_concurrent_append_and_read():
    size, drive = _drive(200, 2000)
    buf = SampleBuffer(50 * size)
    errors = []

    def read():
        try:
            for _ in range(5000):
                if len(buf):
                    assert buf[7].images.shape[0] == 2
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    reader = threading.Thread(target=read)
    reader.start()
    for s in drive:
        buf.append(s)
    reader.join()
    assert not errors and len(buf) == 50


def test_unknown_policy_is_a_clear_error():
    with pytest.raises(ValueError, match='ingest.buffer_policy'):
        SampleBuffer(1000, policy='random')
