"""What the frozen networks give each sample, computed once and reused on revisits.

A frozen net (eval-mode BatchNorm, no optimiser) gives a sample the same depth and the same
ego-motion every time. Stage 3 freezes the depth net, whose forward was about a sixth of a stage-3
step (`sesc bench step --profile`); the polish freezes both (its pose net forward was about a tenth
of an early polish step under py-spy). Keyed by the sample object (held by the cache, so its id is never
reused), bounded in bytes, least recently used first out; cleared whenever a net may change (any
other stage). A second instance holds what depends on a sample's images alone (the temporal term's
identity reprojection, a third of that term's photometric work) and is never cleared.
"""

from __future__ import annotations

import collections
from collections.abc import Callable

import torch
from torch import Tensor

from ..sample import Batch, Sample
from .model import SescModel

MAX_CACHE_MB = 256.0


def _nbytes(tensors: list[Tensor]) -> int:
    return sum(t.numel() * t.element_size() for t in tensors)


class FrozenNetCache:
    def __init__(self, max_mb: float = MAX_CACHE_MB) -> None:
        self.max_bytes = int(max_mb * 1e6)
        self._entries: collections.OrderedDict[tuple[str, int], tuple[Sample, list[Tensor]]] = \
            collections.OrderedDict()
        self._bytes = 0
        self.hits = self.misses = 0

    def clear(self) -> None:
        self._entries.clear()
        self._bytes = 0

    def __len__(self) -> int:
        return len(self._entries)

    def _lookup(self, kind: str, samples: list[Sample]) -> list[list[Tensor] | None]:
        found: list[list[Tensor] | None] = []
        for s in samples:
            hit = self._entries.get((kind, id(s)))
            if hit is not None:
                self._entries.move_to_end((kind, id(s)))
            found.append(None if hit is None else hit[1])
        self.hits += sum(f is not None for f in found)
        self.misses += sum(f is None for f in found)
        return found

    def _store(self, kind: str, sample: Sample, value: list[Tensor]) -> None:
        self._entries[(kind, id(sample))] = (sample, value)
        self._bytes += _nbytes(value)
        while self._bytes > self.max_bytes and len(self._entries) > 1:
            _, (_, old) = self._entries.popitem(last=False)
            self._bytes -= _nbytes(old)

    def depth(self, model: SescModel, samples: list[Sample], batch: Batch) -> list[Tensor]:
        """Per-scale depth (B*N, 1, h, w) of the batch, as ``model.depth_net`` would give it."""
        per_sample = self._lookup('depth', samples)
        for b, s in enumerate(samples):
            if per_sample[b] is None:
                with torch.no_grad():
                    d = model.depth_net(batch.images[b, :, 1], model.intrinsics(batch.K[b:b + 1])[0, :, 0, 0])
                self._store('depth', s, d)
                per_sample[b] = d
        return [torch.cat([d[k] for d in per_sample]) for k in range(len(per_sample[0]))]

    def _batched(self, kind: str, samples: list[Sample], compute: Callable[[list[int]], Tensor]) -> Tensor:
        """The batch's entries of ``kind``, stacked; ``compute(rows)`` gives the missed rows' at once."""
        per_sample = self._lookup(kind, samples)
        missed = [b for b, p in enumerate(per_sample) if p is None]
        if missed:
            with torch.no_grad():
                new = compute(missed)
            for j, b in enumerate(missed):
                self._store(kind, samples[b], [new[j]])
                per_sample[b] = [new[j]]
        return torch.stack([p[0] for p in per_sample])

    def identity(self, samples: list[Sample], batch: Batch) -> Tensor:
        """The temporal term's identity reprojection error (B, N, 2, 1, H, W) of the batch
        (``SescModel.identity_errors``): it depends on the images alone, so it never goes stale."""
        return self._batched('identity', samples, lambda rows: SescModel.identity_errors(batch.images[rows]))

    def poses(self, model: SescModel, samples: list[Sample], batch: Batch) -> Tensor:
        """Ego-motion (B, N, 2, 4, 4) of the batch, as ``model.predict_poses`` would give it."""
        return self._batched('poses', samples, lambda rows: model.predict_poses(batch.select(rows)))
