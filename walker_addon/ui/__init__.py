"""The Blender UI: settings on armature objects, operators and the sidebar panels, thin over bake()."""
