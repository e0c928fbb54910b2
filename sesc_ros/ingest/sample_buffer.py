"""Thread-safe bounded store of training samples for the live node.

Policy when full (``max_bytes``): the oldest sample is dropped first, so the buffer always holds
the most recent drive; drops are counted. Readers index it like a list (the trainer's source).
"""

from __future__ import annotations

import collections
import threading

from ..sample import Sample


class SampleBuffer:
    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self._items: collections.deque[Sample] = collections.deque()
        self._bytes = 0
        self._lock = threading.Lock()
        self.evicted = 0
        self.added = 0

    def append(self, sample: Sample) -> None:
        with self._lock:
            self._items.append(sample)
            self._bytes += sample.nbytes
            self.added += 1
            while self._bytes > self.max_bytes and len(self._items) > 1:
                old = self._items.popleft()
                self._bytes -= old.nbytes
                self.evicted += 1

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

    def __getitem__(self, i: int) -> Sample:
        with self._lock:
            return self._items[i % len(self._items)]

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0

    @property
    def nbytes(self) -> int:
        with self._lock:
            return self._bytes
