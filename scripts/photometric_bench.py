"""Forward + backward time of the photometric error: the one-node version (``photometric_error``)
against its definition through autograd (``photometric_error_reference``), alternated.

    .venv/bin/python scripts/photometric_bench.py [--threads 2] [--calls 20]

Shapes: a ddad6 stage-3 step's temporal batch and a spatial overlap band (docs/benchmarks.md "Session 17").
"""

from __future__ import annotations

import argparse
import time

import torch

from sesc_ros.method.losses.photometric import photometric_error, photometric_error_reference, target_stats

SHAPES = {'temporal batch': (24, 3, 96, 160), 'spatial band': (36, 3, 58, 48)}


def _time(fn, x: torch.Tensor, target, weight: torch.Tensor, calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        torch.autograd.grad(fn(x, target), x, weight)
    return (time.perf_counter() - t0) / calls * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--calls', type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    for name, shape in SHAPES.items():
        x = torch.rand(shape, generator=g).requires_grad_(True)
        target = target_stats(torch.rand(shape, generator=g))
        weight = torch.rand(shape[0], 1, *shape[2:], generator=g)
        _time(photometric_error, x, target, weight, 2)  # first-call allocations
        for _ in range(3):
            ref = _time(photometric_error_reference, x, target, weight, args.calls)
            fused = _time(photometric_error, x, target, weight, args.calls)
            print(f'{name:<15} {tuple(shape)}: definition {ref:6.1f} ms, one node {fused:6.1f} ms ({ref / fused:.2f}x)')


if __name__ == '__main__':
    main()
