"""Depth of each sample while the depth net is frozen (stage 3): computed once, reused on revisits.

A frozen net (eval-mode BatchNorm, no optimiser) gives a sample the same depth every time, and a
stage-3 step otherwise spends about a sixth of its time re-running it (`sesc bench step --profile`).
Keyed by the sample object (held by the cache, so its id is never reused), bounded in bytes, least
recently used first out; cleared whenever the depth net may change (any other stage).
"""

from __future__ import annotations

import collections

import torch
from torch import Tensor

from ..sample import Batch, Sample
from .model import SescModel

MAX_CACHE_MB = 256.0


class FrozenDepthCache:
    def __init__(self, max_mb: float = MAX_CACHE_MB) -> None:
        self.max_bytes = int(max_mb * 1e6)
        self._entries: collections.OrderedDict[int, tuple[Sample, list[Tensor]]] = collections.OrderedDict()
        self._bytes = 0
        self.hits = self.misses = 0

    def clear(self) -> None:
        self._entries.clear()
        self._bytes = 0

    def __len__(self) -> int:
        return len(self._entries)

    def depth(self, model: SescModel, samples: list[Sample], batch: Batch) -> list[Tensor]:
        """Per-scale depth (B*N, 1, h, w) of the batch, as ``model.depth_net`` would give it."""
        per_sample = []
        for b, s in enumerate(samples):
            hit = self._entries.get(id(s))
            if hit is not None:
                self._entries.move_to_end(id(s))
                self.hits += 1
                per_sample.append(hit[1])
                continue
            self.misses += 1
            with torch.no_grad():
                d = model.depth_net(batch.images[b, :, 1], model.intrinsics(batch.K[b:b + 1])[0, :, 0, 0])
            self._entries[id(s)] = (s, d)
            self._bytes += sum(t.numel() * t.element_size() for t in d)
            while self._bytes > self.max_bytes and len(self._entries) > 1:
                _, (_, old) = self._entries.popitem(last=False)
                self._bytes -= sum(t.numel() * t.element_size() for t in old)
            per_sample.append(d)
        return [torch.cat([d[k] for d in per_sample]) for k in range(len(per_sample[0]))]
