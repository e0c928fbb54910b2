"""Importing the package keeps freed CPU tensor memory in the process (no page faults when the
next step reuses it), unless the user set glibc's malloc in the environment."""

import os
import subprocess
import sys

import pytest

# the resident memory a freed 16 MB tensor gives back to the kernel, in 4 KB pages
PROBE = '''
import sesc_ros, torch
def resident():
    return int(open('/proc/self/statm').read().split()[1])
x = torch.ones(4_000_000)
before = resident()
del x
print(sesc_ros.MALLOC_TUNED, before - resident())
'''
PAGES = 4 * 4_000_000 // 4096


def _probe(env: dict[str, str]) -> tuple[str, int]:
    run = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True, text=True, check=True)
    tuned, returned = run.stdout.split()
    return tuned, int(returned)


@pytest.mark.skipif(not sys.platform.startswith('linux') or not os.confstr('CS_GNU_LIBC_VERSION'),
                    reason='glibc only')
def test_freed_tensor_memory_stays_in_the_process_and_a_users_malloc_setting_wins():
    env = {k: v for k, v in os.environ.items() if not k.startswith('MALLOC_') and k != 'GLIBC_TUNABLES'}
    tuned, returned = _probe(env)
    assert tuned == 'True' and returned < 0.1 * PAGES, returned  # kept for the next step's tensors
    # the user's choice (here glibc's own fixed threshold) is left alone: the block was its own mapping
    tuned, returned = _probe({**env, 'MALLOC_MMAP_THRESHOLD_': '131072'})
    assert tuned == 'False' and returned > 0.9 * PAGES, returned
