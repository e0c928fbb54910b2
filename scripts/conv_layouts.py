"""Forward and backward of the networks' costliest convolutions, NCHW against channels-last, with
and without oneDNN (the table in docs/benchmarks.md "Session 28").

    .venv/bin/python scripts/conv_layouts.py [--threads 2] [--repeats 20]
"""

from __future__ import annotations

import argparse
import time

import torch

# (input shape, output channels, kernel, stride, whether the input needs a gradient): the ddad6
# config's depth decoder at 96x160 (6 cameras), its depth head, the pose net's stem (12 frame pairs)
LAYERS = [((6, 16, 98, 162), 16, 3, 1, True), ((6, 16, 98, 162), 1, 3, 1, True),
          ((12, 8, 96, 160), 16, 7, 2, False), ((6, 32, 50, 82), 16, 3, 1, True)]


def time_layer(shape, cout: int, k: int, stride: int, needs_grad: bool, channels_last: bool, onednn: bool,
               repeats: int) -> tuple[float, float]:
    """Milliseconds of one forward and one backward, the mean of ``repeats`` after 3 untimed."""
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    x = torch.randn(*shape).contiguous(memory_format=fmt).requires_grad_(needs_grad)
    conv = torch.nn.Conv2d(shape[1], cout, k, stride).to(memory_format=fmt)
    forward = backward = 0.0
    with torch.backends.mkldnn.flags(enabled=onednn):
        for i in range(repeats + 3):
            t0 = time.perf_counter()
            y = conv(x)
            t1 = time.perf_counter()
            y.backward(torch.ones_like(y))
            if i >= 3:
                forward += t1 - t0
                backward += time.perf_counter() - t1
    return forward / repeats * 1e3, backward / repeats * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--repeats', type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    for shape, cout, k, stride, needs_grad in LAYERS:
        for channels_last in (False, True):
            for onednn in (True, False):
                f, b = time_layer(shape, cout, k, stride, needs_grad, channels_last, onednn, args.repeats)
                print(f'{shape} -> {cout}, {k}x{k}/{stride}  {"channels-last" if channels_last else "NCHW":<13} '
                      f'{"oneDNN" if onednn else "native":<6}  forward {f:6.2f} ms  backward {b:6.2f} ms', flush=True)


if __name__ == '__main__':
    main()
