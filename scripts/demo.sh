#!/usr/bin/env bash
# Set up pip bpy and bake the embedded demo scene: ./scripts/demo.sh [OUT.blend]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-demo.blend}
py=$("$root/scripts/setup_env.sh" 5.0.1)
"$py" "$root/scripts/bake_cli.py" --demo --out "$out" --report "${out%.blend}.json"
