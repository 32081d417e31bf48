#!/usr/bin/env bash
# Run Walker's tests on each supported pip bpy, setting each one up first (default: 4.5.15 LTS, 5.0.1, 5.3.0).
#   ./scripts/test.sh                 # every version
#   ./scripts/test.sh 5.0.1 -- -k cli # one version, extra pytest arguments after --
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
versions=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do versions+=("$1"); shift; done
[ "${1:-}" = "--" ] && shift
[ ${#versions[@]} -gt 0 ] || versions=(4.5.15 5.0.1 5.3.0)

cd "$root"
status=0
for v in "${versions[@]}"; do
  py=$(scripts/setup_env.sh "$v")
  echo "== Blender $v ($("$py" -c 'import sys; print("Python %d.%d" % sys.version_info[:2])'))"
  "$py" -m pytest "$@" || status=1
done
exit $status
