"""sesc_ros: targetless extrinsic self-calibration of multi-camera rigs (SESC) for ROS 2."""

import os

__version__ = '0.1.0'

# torch's CPU threads (GNU OpenMP) spin between parallel regions by default. Two runs side by side
# on the same cores, or a trainer beside the live node's callbacks, then spin against each other:
# measured in session 26 (docs/benchmarks.md), two ddad6 stage-3 steps side by side on 2 cores took
# 0.99-1.04 s each against 0.26 s alone, and 0.39 s with the threads sleeping when idle, at the same
# time alone. It must be set before torch loads its OpenMP runtime, hence here; a value the user set wins.
os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')

# Large CPU tensors from the heap, freed memory kept: faster steps at the price of holding the
# process's peak memory (figures in sesc_ros/allocator.py). glibc settings in the environment win.
from .allocator import keep_freed_memory

MALLOC_TUNED = keep_freed_memory()
