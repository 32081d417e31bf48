"""--export: the baked character (the armature, its baked Action, the meshes skinned to it) written with
Blender's own exporter for the file's extension, over the bake's frames at the scene's frame rate.

The exporter settings are the ones the round trip of tests/test_export.py needs to bring every frame
back (README, "Game engines").
"""

import contextlib
import os

FORMATS = {".glb": "glTF", ".gltf": "glTF", ".fbx": "FBX", ".usd": "USD", ".usda": "USD", ".usdc": "USD"}


def format_of(path):
    """The format an --export file's extension names, or None."""
    return FORMATS.get(os.path.splitext(path)[1].lower())


def format_error(path):
    """Why Walker cannot export to `path` (its extension names no format it exports), or None."""
    if format_of(path) is not None:
        return None
    given = os.path.splitext(path)[1] or "no extension"
    *others, last = FORMATS
    return f"'{path}' is not a format Walker exports ({given}); give a file ending in {', '.join(others)} or {last}"


def check_format(path):
    """Refuse an --export file whose extension names no format Walker exports, before any bake."""
    from walker_cli.options import InputError

    if (error := format_error(path)) is not None:
        raise InputError(f"--export {error}")


def write(path, armatures, frames):
    """The characters of `armatures` written to `path`, in the format of its extension, over the bakes'
    `frames` (first, last). The scene's selection, active object, frame range and current frame are
    put back afterwards, so the file is as it was."""
    import bpy

    with _exporting(bpy.context, [ob for armature in armatures for ob in character(armature)], frames):
        EXPORTERS[format_of(path)](bpy, path, armatures[0].animation_data.action.name)


def character(armature):
    """The armature and the meshes it deforms (an Armature modifier on it): not the terrain or path."""
    import bpy

    skinned = [
        ob
        for ob in bpy.data.objects
        if ob.type == "MESH" and any(m.type == "ARMATURE" and m.object == armature for m in ob.modifiers)
    ]
    return [armature, *skinned]


@contextlib.contextmanager
def _exporting(context, objects, frames):
    """`objects` alone selected, the first active, the scene over `frames`; all as it was afterwards."""
    scene, view_layer = context.scene, context.view_layer
    selected = [ob for ob in view_layer.objects if ob.select_get()]
    active, before = view_layer.objects.active, (scene.frame_start, scene.frame_end, scene.frame_current)
    try:
        for ob in selected:
            ob.select_set(False)
        for ob in objects:
            ob.select_set(True)
        view_layer.objects.active = objects[0]
        scene.frame_start, scene.frame_end = frames
        yield
    finally:
        for ob in view_layer.objects:
            ob.select_set(ob in selected)
        view_layer.objects.active = active
        scene.frame_start, scene.frame_end = before[:2]
        scene.frame_set(before[2])


def _gltf(bpy, path, name):
    """glTF: one animation named `name`, the armatures' Actions (not every Action they could play: the
    base walks too).
    A .gltf is written with its buffers embedded, so that it is one file, renamed into place whole:
    the exporter offers that format only where its preference allows it, which is set for the export."""
    prefs = bpy.context.preferences.addons["io_scene_gltf2"].preferences
    allowed = prefs.allow_embedded_format
    prefs.allow_embedded_format = True
    try:
        bpy.ops.export_scene.gltf(
            filepath=path,
            export_format="GLB" if path.lower().endswith(".glb") else "GLTF_EMBEDDED",
            use_selection=True,
            export_animation_mode="ACTIVE_ACTIONS",
            export_frame_range=True,
            export_force_sampling=True,
            export_nla_strips_merged_animation_name=name,
        )
    finally:
        prefs.allow_embedded_format = allowed


def _fbx(bpy, path, name):
    """FBX: its key reduction off (at its default it moves the feet by millimetres), no leaf bones, one
    take of the armatures' Actions (FBX names it after the armature and the scene, not `name`)."""
    bpy.ops.export_scene.fbx(
        filepath=path,
        use_selection=True,
        object_types={"ARMATURE", "MESH"},
        add_leaf_bones=False,
        bake_anim=True,
        bake_anim_use_all_actions=False,
        bake_anim_use_nla_strips=False,
        bake_anim_force_startend_keying=True,
        bake_anim_simplify_factor=0.0,
    )


def _usd(bpy, path, name):
    """USD: the armatures as skeletons, their Actions as skeletal animation (USD's time codes are the
    frames, at the scene's rate); the meshes' textures referred to where they are, not copied into a
    folder beside the file, so the export stays one file, renamed into place whole."""
    bpy.ops.wm.usd_export(
        filepath=path,
        selected_objects_only=True,
        export_animation=True,
        export_armatures=True,
        export_textures_mode="KEEP",
    )


EXPORTERS = {"glTF": _gltf, "FBX": _fbx, "USD": _usd}
