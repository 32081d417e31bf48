#!/usr/bin/env bash
# Run Walker's tests on each supported pip bpy, setting each one up first (default: 4.5.15 LTS, 5.0.1, 5.3.0).
#   ./scripts/test.sh                 # every version
#   ./scripts/test.sh 5.0.1 -- -k cli # one version, extra pytest arguments after --
# A version that cannot be set up (its Python is not installed, pip fails) is skipped, and named with
# the reason at the end. Exit status: 1 if a run failed or no version could be set up, else 0; on CI
# (CI=true in the environment) a version skipped fails too, so CI runs every version or fails.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
versions=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do versions+=("$1"); shift; done
[ "${1:-}" = "--" ] && shift
[ ${#versions[@]} -gt 0 ] || versions=(4.5.15 5.0.1 5.3.0)

cd "$root"
passed=() failed=() skipped=()
err=$(mktemp)
trap 'rm -f "$err"' EXIT
for v in "${versions[@]}"; do
  if py=$(scripts/setup_env.sh "$v" 2>"$err"); then
    cat "$err" >&2
    echo "== Blender $v ($("$py" -c 'import sys; print("Python %d.%d" % sys.version_info[:2])'))"
    if "$py" -m pytest "$@"; then passed+=("$v"); else failed+=("$v"); fi
  else
    cat "$err" >&2
    why=$(grep -v '^[[:space:]]*$' "$err" | tail -n 1 || true)
    why=${why#setup_env: }
    why=${why:-scripts/setup_env.sh $v failed}
    echo "== Blender $v: skipped: $why" >&2
    skipped+=("$v: $why")
  fi
done

echo "== passed: ${passed[*]:-none}; failed: ${failed[*]:-none}; skipped: ${#skipped[@]}"
for s in ${skipped[@]+"${skipped[@]}"}; do echo "== skipped Blender $s" >&2; done
if [ ${#failed[@]} -gt 0 ]; then
  exit 1
elif [ ${#passed[@]} -eq 0 ]; then
  echo "test.sh: no version could be set up, so no tests ran" >&2
  exit 1
elif [ ${#skipped[@]} -gt 0 ] && [ "${CI:-}" = true ]; then
  echo "test.sh: on CI (CI=true) every version must run; ${#skipped[@]} could not be set up" >&2
  exit 1
fi
