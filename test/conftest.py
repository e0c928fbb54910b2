"""Test harness: DDS on loopback only, the venv as ament prefix, small torch thread pool."""

import os
import sys
from pathlib import Path

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / 'shared' / 'data'
SESC = str(Path(sys.prefix) / 'bin' / 'sesc')  # the installed console script
