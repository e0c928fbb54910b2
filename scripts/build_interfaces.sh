#!/usr/bin/env bash
# Build the ROS 2 interface packages that PyPI ships no wheel for (tf2_msgs) into .venv, from
# their definitions in interfaces/, with the rosidl toolchain of the Jazzy wheels.
# Idempotent (a stamp keyed on interfaces/ and this script); a no-op where a ROS 2 install
# already provides the package. Called by setup_env.sh; ../shared/ROS2.md has the background.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="${1:-$root/.venv}"
py="$venv/bin/python"
stamp="$venv/.sesc_interfaces_stamp"
key="$(cat "$0" $(find "$root/interfaces" -type f | sort) | sha256sum | cut -d' ' -f1)"

# A real ROS 2 install (sourced setup.bash) already has tf2_msgs outside the venv: use it.
where="$("$py" -c 'import tf2_msgs.msg, os; print(os.path.dirname(tf2_msgs.__file__))' 2>/dev/null || true)"
if [[ -n "$where" && "$where" != "$venv"/* ]]; then
  echo "[interfaces] tf2_msgs from the ROS 2 install ($where)"
  exit 0
fi
if [[ -n "$where" && -f "$stamp" && "$(cat "$stamp")" == "$key" ]]; then
  exit 0
fi

echo "[interfaces] building tf2_msgs into $venv"
# The wheels' exported CMake targets name the include dirs of the machine they were built on;
# point them at this Python's headers and this numpy before CMake reads them.
py_include="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
np_include="$("$py" -c 'import numpy; print(numpy.get_include())')"
{ grep -rl --include='*.cmake' '/opt/python/cp311-cp311' "$venv/share" 2>/dev/null || true; } | while read -r f; do
  sed -i -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_include#g" \
         -e "s#/opt/python/cp311-cp311/include/python3.11#$py_include#g" "$f"
done

build="$(mktemp -d)"
trap 'rm -rf "$build"' EXIT
for pkg in "$root"/interfaces/*/; do
  name="$(basename "$pkg")"
  # PATH: the generators run `python3` and the ament scripts from the venv
  PATH="$venv/bin:$PATH" AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv" \
    cmake -S "$pkg" -B "$build/$name" -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_PREFIX_PATH="$venv" \
      -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release >"$build/$name.log" 2>&1 \
    || { cat "$build/$name.log"; echo "[interfaces] cmake failed for $name" >&2; exit 1; }
  PATH="$venv/bin:$PATH" make -C "$build/$name" -j"$(nproc)" install >>"$build/$name.log" 2>&1 \
    || { tail -50 "$build/$name.log"; echo "[interfaces] build failed for $name" >&2; exit 1; }
done
"$py" -c 'from tf2_msgs.msg import TFMessage; TFMessage()'
echo "$key" > "$stamp"
echo "[interfaces] done"
