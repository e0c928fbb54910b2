"""The package sets torch's OpenMP threads to sleep when idle, unless the user chose otherwise."""

import os
import subprocess
import sys

PROBE = 'import os, sesc_ros, torch; torch.ones(1); print(os.environ.get("OMP_WAIT_POLICY"))'


def _policy(env: dict[str, str]) -> str:
    run = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True, text=True, check=True)
    assert 'libgomp' not in run.stderr, run.stderr  # the runtime accepted the value
    return run.stdout.strip()


def test_importing_the_package_makes_idle_threads_sleep_and_a_users_choice_wins():
    env = {k: v for k, v in os.environ.items() if k != 'OMP_WAIT_POLICY'}
    assert _policy(env) == 'PASSIVE'
    assert _policy({**env, 'OMP_WAIT_POLICY': 'ACTIVE'}) == 'ACTIVE'
