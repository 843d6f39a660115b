#!/usr/bin/env bash
# Creates .venv (if missing or stale) and installs p2v_jax with its test extra.
# Installs the Debian packages headless MuJoCo rendering needs when they are
# missing and we are root; otherwise names them.
set -euo pipefail
cd "$(dirname "$0")/.."
need=()
for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing system packages: ${need[*]}" >&2
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
      apt-get install -y -qq "${need[@]}" >/dev/null
  else
    echo "warning: missing system packages for headless MuJoCo rendering:" \
         "${need[*]} (install them as root: apt-get install ${need[*]})" >&2
  fi
fi
PY=${PYTHON:-python3}
stamp=.venv/.p2v-installed
if [ ! -x .venv/bin/python ] || [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "installing p2v_jax into .venv (about a minute on a fresh machine)" >&2
  "$PY" -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -e ".[dev]"
  touch "$stamp"
fi
