"""glibc's malloc settings for torch's large CPU tensors: keep freed memory in the process.

A trainer step allocates and frees dozens of 2-50 MB tensors (the warp and SSIM batches) and
hundreds of MB in all. By default glibc serves the larger ones from fresh ``mmap`` pages and gives a
freed heap top back to the kernel, so the next step pays a page fault for every 4 KB it touches again.
Measured in session 27 (docs/benchmarks.md, 2 cores): the polish at twice the training resolution
1.65x (stereo) and 2.1x (ddad6) faster a step, a default ddad6 calibration 1.04x, at the cost of
holding the process's peak memory (3.3 GB against 2.3 GB on ddad6). A trim threshold of 256 MB kept
none of the gain: the step frees more than that at the top of the heap. The same remedy as the
jemalloc / tcmalloc that PyTorch's CPU performance guide recommends, with the allocator already loaded.
"""

from __future__ import annotations

import ctypes
import os

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # <malloc.h>
MMAP_THRESHOLD = 32 * 1024 * 1024  # the largest glibc accepts on 64-bit: larger blocks still map
TRIM_THRESHOLD = 2**31 - 1          # mallopt takes an int: never give the heap's top back
# the user's own choice of these (environment, read by glibc at start) wins
USER_SETTINGS = ('MALLOC_MMAP_THRESHOLD_', 'MALLOC_TRIM_THRESHOLD_', 'MALLOC_TOP_PAD_', 'MALLOC_MMAP_MAX_')


def keep_freed_memory() -> bool:
    """Serve blocks up to 32 MB from the heap and keep what is freed; True when glibc took it.

    A no-op (False) on other C libraries, or when the environment already sets glibc's malloc."""
    if any(k in os.environ for k in USER_SETTINGS) or 'glibc.malloc.' in os.environ.get('GLIBC_TUNABLES', ''):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
