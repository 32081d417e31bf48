"""The choices a bake's settings take. Free of bpy, so the command line offers them before it imports bpy."""

# The armature local axes a character may face, Blender's -Y first (the panel's enum keeps this order).
AXES = {"-Y": (0, -1, 0), "Y": (0, 1, 0), "-X": (-1, 0, 0), "X": (1, 0, 0), "-Z": (0, 0, -1), "Z": (0, 0, 1)}

HOLES = ("error", "hold")  # what a bake does over a hole in the terrain under the path

DEMO_RIGS = ("walker", "rigify-metarig", "rigify")  # the rigs the embedded demo walks on


def default_action_name(armature):
    """The Action a bake writes when nothing names it, for the armature named `armature`."""
    return f"{armature}_walk"


def action_name(given, armature):
    """The Action a bake writes: the name `given` (a Settings.action_name), else the default."""
    return given or default_action_name(armature)


VERIFY = ("risky", "all")  # the frames the playback check plays: the risky ones and a spread, or every one

ROOT_MOTION = ("object", "bone")  # what carries the travel along the path: the armature object, or its root bone
