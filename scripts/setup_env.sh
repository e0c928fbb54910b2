#!/usr/bin/env bash
# Create .venv inside the checkout with the pinned dependencies and sesc_ros itself.
# Idempotent: a stamp file keyed on the dependency files makes a re-run a no-op.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/.venv"
python="${PYTHON:-python3}"
stamp="$venv/.sesc_setup_stamp"
key="$(cat "$root/requirements.txt" "$root/requirements-interfaces.txt" "$root/setup.py" "$root/setup.cfg" "$root/package.xml" | sha256sum | cut -d' ' -f1)"

# tf2_msgs needs cmake and a C compiler; without them everything else still works (the node then
# runs without /tf_static), so say so loudly and go on; the next run tries again
interfaces_or_warn() {
  bash "$root/scripts/build_interfaces.sh" "$venv" || echo "[setup] WARNING: tf2_msgs could not be built (needs cmake" \
    "and a C compiler): the node will run without /tf_static in or out, and test_tf.py will fail" >&2
}

if [[ -f "$stamp" && "$(cat "$stamp")" == "$key" && -x "$venv/lib/sesc_ros/calibrator" ]]; then
  interfaces_or_warn  # its own stamp: a no-op when built
  exit 0
fi

echo "[setup] creating $venv"
[[ -x "$venv/bin/python" ]] || "$python" -m venv "$venv"
"$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$root/requirements.txt" \
  -r "$root/requirements-interfaces.txt"
# Editable install of the Python package (code changes need no reinstall).
"$venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e "$root"
# Editable wheels skip setup.py's data_files, so lay out the ament share like
# `colcon build --symlink-install`: index marker, package.xml, config/ and launch/ as symlinks.
mkdir -p "$venv/share/ament_index/resource_index/packages" "$venv/share/sesc_ros"
ln -sfn "$root/resource/sesc_ros" "$venv/share/ament_index/resource_index/packages/sesc_ros"
for item in package.xml config launch checkpoints; do ln -sfn "$root/$item" "$venv/share/sesc_ros/$item"; done
# pip puts console scripts in bin/; `ros2 run` looks in <prefix>/lib/<package>/ (colcon does this via setup.cfg).
mkdir -p "$venv/lib/sesc_ros"
install -m 755 "$venv/bin/calibrator" "$venv/lib/sesc_ros/calibrator"
# tf2_msgs (for /tf_static in and out) has no wheel: build it from its interface definition
interfaces_or_warn
# the losses' C kernels (built on first use anyway; here so that a missing compiler shows now)
"$venv/bin/python" -c "from sesc_ros.method import kernels; print('[setup] kernels:', *kernels.build_all())" \
  || echo "[setup] WARNING: the C kernels could not be built (needs a C compiler): training runs on the" \
    "torch code, 1.2-1.6x slower a step" >&2
echo "$key" > "$stamp"
echo "[setup] done"
