"""A headless contact sheet of a bake: a few frames, the walker on the terrain seen from its side.

Workbench renders each frame without a display. Armatures do not render, so for the render the rig
gets a temporary body: one mesh with a box per deforming bone (sized by the bone's length, widened
to span the bone's children), skinned rigidly to its bone by an Armature modifier. A temporary
orthographic camera stands to the walker's side on every frame, a little above it: its right side (it
walks left to right), or its left where the ground is lower there, so ground rising towards the camera
does not hide the feet; its near plane cuts away whatever lies between the camera and NEAR_CUT in
front of the walker. The frames are composed with numpy over a flat sky into one PNG, each labelled
with its frame number. Everything temporary is removed afterwards and the scene's render settings,
camera and current frame are put back, so a file saved after the preview is the file it would have
been without it.
"""

import os
import struct
import tempfile
import zlib

import bpy
import numpy as np
from mathutils import Matrix, Vector

from ..core.errors import WalkerError

FRAME_SIZE = (320, 240)
COUNT = 6
COLUMNS = 3
BODY_COLOR = (0.85, 0.35, 0.12, 1.0)
VIEW_HEIGHT = 3.2  # metres of the world each frame shows, top to bottom (orthographic)
CAMERA_DISTANCE = 12.0  # metres from the walker
CAMERA_ELEVATION = 0.2  # radians above the horizontal, so the ground around the walker shows
NEAR_CUT = 0.8  # metres in front of the walker where the view starts
LOOK_ASIDE = 0.8  # metres to each side where the ground height picks the camera's side
SKY = (0.78, 0.86, 0.95)
GAP = 4  # pixels between frames

# Render settings the preview changes, restored afterwards: (path from the scene, attribute).
_SETTINGS = [
    ("render", "engine"),
    ("render", "resolution_x"),
    ("render", "resolution_y"),
    ("render", "resolution_percentage"),
    ("render", "pixel_aspect_x"),
    ("render", "pixel_aspect_y"),
    ("render", "film_transparent"),
    ("render", "use_border"),
    ("render", "use_stamp"),
    ("render.image_settings", "file_format"),
    ("render.image_settings", "color_mode"),
    ("render.image_settings", "color_depth"),
    ("display.shading", "light"),
    ("display.shading", "color_type"),
    ("display.shading", "show_shadows"),
    ("display.shading", "show_cavity"),
    ("display.shading", "show_object_outline"),
    ("view_settings", "view_transform"),
    ("view_settings", "look"),
    ("view_settings", "exposure"),
    ("view_settings", "gamma"),
    ("", "camera"),
]


def spread_frames(frames, count=COUNT):
    """`count` frames spread evenly over the sorted frames given, first and last included."""
    frames = sorted(int(f) for f in frames)
    if not frames:
        raise WalkerError("no frames to preview")
    idx = np.unique(np.linspace(0, len(frames) - 1, min(count, len(frames))).round().astype(int))
    return [frames[i] for i in idx]


def write_preview(filepath, armature, frames, scene=None, size=FRAME_SIZE, columns=COLUMNS):
    """Render `frames` of `armature` and write the contact sheet as a PNG; returns the pixels."""
    sheet = contact_sheet(armature, frames, scene, size, columns)
    save_png(filepath, sheet)
    return sheet


def contact_sheet(armature, frames, scene=None, size=FRAME_SIZE, columns=COLUMNS):
    """(H, W, 4) float RGBA of the frames rendered side on, `columns` to a row, top-left first."""
    scene = scene or bpy.context.scene
    if armature is None or armature.type != "ARMATURE":
        raise WalkerError("the preview needs an armature")
    frames = [int(f) for f in frames]
    if not frames:
        raise WalkerError("no frames to preview")
    tiles = render_frames(armature, frames, scene, size)
    for tile, frame in zip(tiles, frames):
        _label(tile, str(frame))
    return _compose(tiles, columns)


def render_frames(armature, frames, scene, size=FRAME_SIZE):
    """One (h, w, 4) float RGBA image per frame, top row first."""
    saved = [(path, attr, getattr(_owner(scene, path), attr)) for path, attr in _SETTINGS]
    frame_before = scene.frame_current, scene.frame_subframe
    had_result = any(img.type == "RENDER_RESULT" for img in bpy.data.images)
    temp = {}
    folder = tempfile.mkdtemp(prefix="walker_preview_")
    try:
        _setup(scene, size)
        body = temp["body"] = _body(armature, scene)
        cam = temp["camera"] = _camera(scene)
        scene.camera = cam
        tiles = []
        for k, frame in enumerate(frames):
            scene.frame_set(frame)
            target, facing = _walker_view(armature, body, scene, frame)
            side = _low_side(scene, target, Vector((facing.y, -facing.x, 0.0)))
            look = side * np.cos(CAMERA_ELEVATION) + Vector((0.0, 0.0, np.sin(CAMERA_ELEVATION)))
            cam.matrix_world = (
                Matrix.Translation(target + look * CAMERA_DISTANCE)
                @ (-look).to_track_quat("-Z", "Y").to_matrix().to_4x4()
            )
            bpy.ops.render.render(scene=scene.name)
            path = os.path.join(folder, f"frame_{k:03d}.png")
            result = next(i for i in bpy.data.images if i.type == "RENDER_RESULT")
            result.save_render(path, scene=scene)
            tiles.append(_over_sky(read_png(path, size)))
        return tiles
    finally:
        _remove(temp)
        if not had_result:  # the render made one: leave the file's images as they were
            for img in [i for i in bpy.data.images if i.type == "RENDER_RESULT"]:
                bpy.data.images.remove(img)
        for path, attr, value in saved:
            try:
                setattr(_owner(scene, path), attr, value)
            except (AttributeError, TypeError, ValueError):
                pass
        scene.frame_set(frame_before[0], subframe=frame_before[1])
        for name in os.listdir(folder):
            os.remove(os.path.join(folder, name))
        os.rmdir(folder)


def save_png(filepath, rgba):
    """Write (H, W, 4) float RGBA in 0-1, top row first, as an 8-bit RGB PNG (zlib, each row Sub-filtered)."""
    rgb = (np.clip(rgba[..., :3], 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
    h, w, _ = rgb.shape
    rows = rgb.reshape(h, w * 3).astype(np.int16)
    left = np.zeros_like(rows)
    left[:, 3:] = rows[:, :-3]
    data = np.concatenate([np.ones((h, 1), np.uint8), ((rows - left) % 256).astype(np.uint8)], axis=1)

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    with open(filepath, "wb") as f:
        f.write(
            b"\x89PNG\r\n\x1a\n"
            + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(data.tobytes(), 9))
            + chunk(b"IEND", b"")
        )


# ------------------------------------------------------------------------------- the scene
def _owner(scene, path):
    ob = scene
    for part in filter(None, path.split(".")):
        ob = getattr(ob, part)
    return ob


def _setup(scene, size):
    r = scene.render
    r.engine = "BLENDER_WORKBENCH"
    r.resolution_x, r.resolution_y = size
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.film_transparent = True  # the sky is put in behind afterwards: the scene's world is not touched
    r.use_border = False
    r.use_stamp = False
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGBA"
    r.image_settings.color_depth = "8"
    sh = scene.display.shading
    sh.light = "STUDIO"
    sh.color_type = "OBJECT"
    sh.show_shadows = True
    sh.show_cavity = False
    sh.show_object_outline = False
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0


def _body(armature, scene):
    """A mesh with one box per deforming bone, each vertex weighted fully to its bone, deformed by
    an Armature modifier, so it follows the pose in the render."""
    bones = [b for b in armature.data.bones if b.use_deform] or list(armature.data.bones)
    verts, faces, groups = [], [], []
    corners = np.array([(x, y, z) for x in (-0.5, 0.5) for y in (0.0, 1.0) for z in (-0.5, 0.5)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    for bone in bones:
        m = np.array(bone.matrix_local)
        length = bone.length
        thick = float(np.clip(0.28 * length, 0.03, 0.13))
        width, depth = thick, thick
        kids = [np.array(c.head_local) - np.array(bone.head_local) for c in bone.children]
        if kids:  # span the children's heads across the bone (a chest from shoulder to shoulder)
            width = max(width, 2 * max(abs(k @ m[:3, 0]) for k in kids) + thick)
            depth = max(depth, min(0.5 * width, 0.22))
        local = corners * (width, length, depth)
        world = local @ m[:3, :3].T + m[:3, 3]
        base = len(verts)
        verts.extend(world.tolist())
        faces.extend([tuple(base + i for i in q) for q in quads])
        groups.append((bone.name, range(base, base + 8)))
    mesh = bpy.data.meshes.new("walker_preview_body")
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    ob = bpy.data.objects.new("walker_preview_body", mesh)
    scene.collection.objects.link(ob)
    for name, idx in groups:
        ob.vertex_groups.new(name=name).add(list(idx), 1.0, "REPLACE")
    mod = ob.modifiers.new("Armature", "ARMATURE")
    mod.object = armature
    ob.parent = armature  # at the armature's origin: the modifier deforms in the armature's space
    ob.color = BODY_COLOR
    return ob


def _camera(scene):
    data = bpy.data.cameras.new("walker_preview_camera")
    data.type = "ORTHO"
    data.sensor_fit = "VERTICAL"
    data.ortho_scale = VIEW_HEIGHT
    # The near plane cuts away the ground between the camera and the walker, which would hide its feet.
    data.clip_start, data.clip_end = CAMERA_DISTANCE - NEAR_CUT, CAMERA_DISTANCE + 60.0
    ob = bpy.data.objects.new("walker_preview_camera", data)
    scene.collection.objects.link(ob)
    return ob


def _walker_view(armature, body, scene, frame):
    """The point to look at (the middle of the body) and the walker's horizontal heading."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = body.evaluated_get(depsgraph)
    box = np.array([ev.matrix_world @ Vector(c) for c in ev.bound_box])
    target = Vector(((box.min(0) + box.max(0)) / 2).tolist())
    # The heading is the way the armature travels around this frame; a rig standing still faces -Y.
    ends = []
    for f in (frame - 1, frame + 1):
        scene.frame_set(f)
        ends.append(armature.matrix_world.translation.copy())
    scene.frame_set(frame)
    move = ends[1] - ends[0]
    move.z = 0.0
    if move.length < 1e-6:
        move = armature.matrix_world.to_3x3() @ Vector((0.0, -1.0, 0.0))
        move.z = 0.0
    return target, move.normalized() if move.length > 1e-9 else Vector((0.0, -1.0, 0.0))


def _low_side(scene, target, right):
    """`right` (the walker's right: it walks left to right), or its left where the ground is lower, so
    ground rising across the path towards the camera does not hide the feet."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    heights = []
    for side in (right, -right):
        origin = target + side * LOOK_ASIDE + Vector((0.0, 0.0, 1000.0))
        hit, where, *_ = scene.ray_cast(depsgraph, origin, Vector((0.0, 0.0, -1.0)))
        heights.append(where.z if hit else -np.inf)
    return -right if heights[1] < heights[0] - 1e-3 else right


def _remove(temp):
    ob = temp.get("body")
    if ob is not None:
        mesh = ob.data
        bpy.data.objects.remove(ob)
        bpy.data.meshes.remove(mesh)
    ob = temp.get("camera")
    if ob is not None:
        cam = ob.data
        bpy.data.objects.remove(ob)
        bpy.data.cameras.remove(cam)


def _over_sky(tile):
    a = tile[..., 3:4]
    tile[..., :3] = tile[..., :3] * a + np.array(SKY, dtype=np.float32) * (1 - a)
    tile[..., 3] = 1.0
    return tile


def read_png(path, size=None):
    """(h, w, 4) float pixels of a PNG, top row first; `size`, if given, is checked."""
    img = bpy.data.images.load(path, check_existing=False)
    try:
        w, h = img.size
        px = np.empty(w * h * 4, dtype=np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    if size is not None and (w, h) != tuple(size):
        raise WalkerError(f"the preview render came out {w}x{h}, not {size[0]}x{size[1]}")
    return px.reshape(h, w, 4)[::-1].copy()  # Blender's rows run bottom to top


# ------------------------------------------------------------------------------ composing
def _compose(tiles, columns):
    h, w = tiles[0].shape[:2]
    columns = max(1, min(columns, len(tiles)))
    rows = -(-len(tiles) // columns)
    sheet = np.ones((rows * h + (rows + 1) * GAP, columns * w + (columns + 1) * GAP, 4), dtype=np.float32)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        y, x = GAP + r * (h + GAP), GAP + c * (w + GAP)
        sheet[y : y + h, x : x + w] = tile
    sheet[..., 3] = 1.0
    return sheet


# A 3x5 pixel font for the frame numbers.
_GLYPHS = {
    "0": "111101101101111",
    "1": "010110010010111",
    "2": "111001111100111",
    "3": "111001111001111",
    "4": "101101111001001",
    "5": "111100111001111",
    "6": "111100111101111",
    "7": "111001001001001",
    "8": "111101111101111",
    "9": "111101111001111",
    "-": "000000111000000",
}


def _label(tile, text, scale=3, margin=6):
    """Draw `text` in black on a white box in the tile's top-left corner."""
    glyphs = [np.array([int(b) for b in _GLYPHS[ch]], dtype=bool).reshape(5, 3) for ch in text if ch in _GLYPHS]
    if not glyphs:
        return
    bitmap = np.concatenate([np.pad(g, ((0, 0), (0, 1))) for g in glyphs], axis=1)[:, :-1]
    bitmap = np.kron(bitmap, np.ones((scale, scale), dtype=bool))
    bh, bw = bitmap.shape
    pad = scale
    y0, x0 = margin, margin
    if y0 + bh + 2 * pad > tile.shape[0] or x0 + bw + 2 * pad > tile.shape[1]:
        return
    tile[y0 : y0 + bh + 2 * pad, x0 : x0 + bw + 2 * pad, :3] = 1.0
    region = tile[y0 + pad : y0 + pad + bh, x0 + pad : x0 + pad + bw, :3]
    region[bitmap] = 0.0
