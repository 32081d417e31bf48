#!/usr/bin/env bash
# Make (or reuse) a venv with pip bpy of one Blender version, and print its python's path.
#   scripts/setup_env.sh 4.5.15    # Blender 4.5 LTS needs Python 3.11
#   scripts/setup_env.sh 5.0.1     # Blender 5.0.1 needs Python 3.11
#   scripts/setup_env.sh 5.3.0     # Blender 5.1 and later need Python 3.13
set -euo pipefail
version=${1:-5.0.1}
root=$(cd "$(dirname "$0")/.." && pwd)
venv="$root/.venv/bpy-$version"

case "$version" in
  4.5.*|5.0.*) want=3.11 ;;
  *) want=3.13 ;;
esac

find_python() {
  local cand
  for cand in "python$want" "$(command -v pyenv >/dev/null && pyenv root)/versions/$want"*/bin/python3 python3; do
    if command -v "$cand" >/dev/null 2>&1 || [ -x "$cand" ]; then
      if "$cand" -c "import sys; sys.exit(sys.version_info[:2] != tuple(map(int, '$want'.split('.'))))" 2>/dev/null; then
        echo "$cand"; return 0
      fi
    fi
  done
  return 1
}

stamp="$venv/.requirements"
if ! "$venv/bin/python" -c "import bpy, sys; sys.exit(bpy.app.version_string.split()[0] != '$version')" >/dev/null 2>&1; then
  py=$(find_python) || {
    echo "setup_env: Blender $version's bpy needs Python $want: no python$want on PATH or in pyenv (see the README's Two commands)" >&2
    exit 1
  }
  rm -rf "$venv"
  "$py" -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "bpy==$version" >&2
fi
if ! cmp -s "$root/requirements-dev.txt" "$stamp"; then
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$root/requirements-dev.txt" >&2
  cp "$root/requirements-dev.txt" "$stamp"
fi
echo "$venv/bin/python"
