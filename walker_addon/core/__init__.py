"""Pipeline stages on numpy arrays; nothing here imports bpy."""
