#!/usr/bin/env bash
# Build the installable extension zip into dist/ with Blender's own extension builder.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
py=$("$root/scripts/setup_env.sh" 5.0.1)
scripts=$("$py" -c "import bpy; print(bpy.utils.system_resource('SCRIPTS'))" 2>/dev/null | tail -n 1)
mkdir -p "$root/dist"
"$py" "$scripts/addons_core/bl_pkg/cli/blender_ext.py" build --source-dir "$root" --output-dir "$root/dist"
