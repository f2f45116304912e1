#!/usr/bin/env bash
# Create .venv with Python 3.11 and install the project (called by `make`; idempotent).
# On a fresh Debian machine, installs the few system packages it needs when run as root:
# python3-venv (ensurepip), python3-dev (Python.h) and g++ (the mwcv_msgs typesupport build).
set -euo pipefail
VENV=${VENV:-.venv}
PY=${PYTHON:-}
if [ -z "$PY" ]; then
  for c in python3.11 python3; do
    if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PY=$(command -v "$c"); break
    fi
  done
fi
if [ -z "$PY" ]; then
  echo "error: Python 3.11 is required (the ROS 2 Jazzy wheels are built for cp311); set PYTHON=/path/to/python3.11" >&2
  exit 1
fi
need_apt=()
"$PY" -c 'import ensurepip' >/dev/null 2>&1 || need_apt+=(python3-venv)
inc=$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
[ -f "$inc/Python.h" ] || need_apt+=(python3-dev)
command -v g++ >/dev/null 2>&1 || need_apt+=(g++)
command -v gcc >/dev/null 2>&1 || need_apt+=(gcc)
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "bootstrap: installing system packages: ${need_apt[*]}"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}"
  else
    echo "error: missing system packages: ${need_apt[*]} (install them, e.g. sudo apt-get install ${need_apt[*]})" >&2
    exit 1
  fi
fi
if [ ! -x "$VENV/bin/python" ]; then
  echo "bootstrap: creating $VENV with $PY"
  "$PY" -m venv "$VENV"
fi
echo "bootstrap: installing the project and its pinned dependencies into $VENV"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -e '.[msgs,test]' 2>&1 | grep -v "is ignored: it is neither a file nor a directory" || true
"$VENV/bin/python" -c 'import rclpy, numpy, scipy, casadi, filterpy, rosbags, mcap' \
  || { echo "error: the environment in $VENV is broken; remove it and run make again" >&2; exit 1; }
# the fusion core's numba kernels into their on-disk cache next to the source
# (mwcv_localization/core/jit.py): ~15 s of CPU once, so that neither the first mwcv fuse nor
# the test suite's first compiled test compiles them (a failure here only costs that time later)
"$VENV/bin/python" -c 'from mwcv_localization.core.factory import warm_kernels; warm_kernels()' \
  || echo "bootstrap: warning: the fusion kernels were not compiled ahead (mwcv fuse compiles them on first use)" >&2
