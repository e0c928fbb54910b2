"""Thread-safe bounded store of training samples for the live node.

When full (``max_bytes``) a sample is evicted by ``policy``:

- ``informative`` (default): samples are binned by what they make observable, the yaw rate (a left
  or right turn, gentle or sharp, or straight) and the speed; the oldest sample of the fullest bin
  goes. A long straight stretch then replaces older straight driving and keeps the turns that
  determine the rotations and lever arms, while every bin still refreshes with new data.
- ``fifo``: the oldest sample goes (the buffer holds the most recent drive only).

Evictions are counted. Readers index it like a list (the trainer's source).
"""

from __future__ import annotations

import bisect
import collections
import threading

from ..sample import Sample

POLICIES = ('informative', 'fifo')
YAW_EDGES = (-0.15, -0.04, 0.04, 0.15)  # rad/s: sharp right | right | straight | left | sharp left
SPEED_EDGES = (4.0, 9.0, 16.0)           # m/s: manoeuvring | urban | arterial | highway


def sample_bin(sample: Sample) -> tuple[int, int]:
    """(yaw-rate class, speed class) of a sample."""
    return bisect.bisect(YAW_EDGES, sample.yaw_rate), bisect.bisect(SPEED_EDGES, abs(sample.speed))


class SampleBuffer:
    def __init__(self, max_bytes: int, policy: str = 'informative') -> None:
        if policy not in POLICIES:
            raise ValueError(f'ingest.buffer_policy: {policy!r} is not one of {", ".join(POLICIES)}')
        self.max_bytes = int(max_bytes)
        self.policy = policy
        self._items: list[Sample] = []  # in arrival order
        self._bins: list[tuple[int, int]] = []  # each item's bin, same order
        self._counts: collections.Counter[tuple[int, int]] = collections.Counter()
        self._bytes = 0
        self._lock = threading.Lock()
        self.evicted = 0
        self.added = 0

    def append(self, sample: Sample) -> None:
        with self._lock:
            key = sample_bin(sample)
            self._items.append(sample)
            self._bins.append(key)
            self._counts[key] += 1
            self._bytes += sample.nbytes
            self.added += 1
            while self._bytes > self.max_bytes and len(self._items) > 1:
                self._evict()

    def _evict(self) -> None:
        if self.policy == 'fifo':
            i = 0
        else:  # the oldest of the fullest bin (ties: the bin whose oldest sample is oldest)
            fullest = max(self._counts.values())
            i = next(j for j, k in enumerate(self._bins) if self._counts[k] == fullest)
        key = self._bins.pop(i)
        self._counts[key] -= 1
        if not self._counts[key]:
            del self._counts[key]
        self._bytes -= self._items.pop(i).nbytes
        self.evicted += 1

    def bins(self) -> dict[tuple[int, int], int]:
        """Samples held per (yaw-rate class, speed class), for diagnostics and benchmarks."""
        with self._lock:
            return dict(self._counts)

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

    def __getitem__(self, i: int) -> Sample:
        with self._lock:
            return self._items[i % len(self._items)]

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bins.clear()
            self._counts.clear()
            self._bytes = 0

    @property
    def nbytes(self) -> int:
        with self._lock:
            return self._bytes
