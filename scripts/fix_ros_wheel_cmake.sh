#!/usr/bin/env bash
# Re-point the ROS 2 Jazzy wheels' exported CMake targets at this machine's include dirs.
#
# The ros-jazzy-* wheels were built in a manylinux container, and the CMake
# export files they install under VENV/share/*/cmake/ (e.g. the targets of
# std_msgs::std_msgs__rosidl_generator_py) name that container's include dirs:
#   /opt/python/cp311-cp311/include/python3.11
#   /opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include
# CMake refuses to generate any package that uses those targets (every interface
# package, msg_defs/ included) while those dirs do not exist. This rewrites them
# to VENV's interpreter include dir and VENV's numpy include dir.
#
# Idempotent: a rewritten file no longer names /opt/python/cp311-cp311, so a
# second run changes nothing and says so. Prints each file it changed (stdout).
# Exits 1 with one line on stderr if VENV is not a venv with the ROS 2 wheels.
#
# Usage: scripts/fix_ros_wheel_cmake.sh [VENV]
#        VENV defaults to $VIRTUAL_ENV, else this repository's .venv/
# scripts/setup.sh runs it on .venv/; an integrator runs it on the venv of their workspace.
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${1:-${VIRTUAL_ENV:-$repo/.venv}}
foreign=/opt/python/cp311-cp311

die() { printf 'fix_ros_wheel_cmake: error: %s\n' "$*" >&2; exit 1; }

[ -x "$venv/bin/python" ] || die "$venv is not a venv (no bin/python): create one with python3.11 -m venv and pip install -r requirements.txt"
venv=$(cd "$venv" && pwd)
[ -d "$venv/share/ament_index/resource_index/packages" ] \
  || die "no ROS 2 wheels in $venv (no share/ament_index): pip install -r requirements.txt into it first"

py_include=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])') \
  || die "$venv/bin/python does not run"
[ -f "$py_include/Python.h" ] || die "Python headers not found at $py_include (install the python3.11 dev headers)"
np_include=$("$venv/bin/python" -c 'import numpy; print(numpy.get_include())' 2>/dev/null) \
  || die "numpy is not importable in $venv (pip install -r requirements.txt into it)"
[ -d "$np_include" ] || die "numpy's include dir $np_include does not exist"

mapfile -t files < <(grep -rlF "$foreign" "$venv/share" --include='*.cmake' 2>/dev/null | sort || true)
if [ "${#files[@]}" = 0 ]; then
  echo "fix_ros_wheel_cmake: nothing to change: no CMake file under $venv/share names $foreign"
  exit 0
fi

for f in "${files[@]}"; do
  # numpy's path first: it contains the interpreter prefix as a substring.
  sed -i \
    -e "s#$foreign/lib/python3.11/site-packages/numpy/_core/include#$np_include#g" \
    -e "s#$foreign/include/python3.11#$py_include#g" \
    "$f"
  echo "fix_ros_wheel_cmake: re-pointed ${f#"$venv"/}"
done
left=$(grep -rlF "$foreign" "$venv/share" --include='*.cmake' 2>/dev/null | head -1 || true)
if [ -n "$left" ]; then
  die "$left still names a path this script does not know: $(grep -oE "$foreign[^;\" ]*" "$left" | head -1)"
fi
echo "fix_ros_wheel_cmake: re-pointed ${#files[@]} CMake files in $venv at $py_include and $np_include"
