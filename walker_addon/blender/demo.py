"""The embedded demo: a rig, its five base walks, a hilly terrain and an S-shaped path.

Builds everything into the current bpy data from the JSON presets in the repository's ``presets/``
folder (made by ``scripts/make_demo_walks.py``).
"""

import json
import math

import bpy
import numpy as np

from ..core.pose import ROLES
from ..presets import preset_path
from . import actions

TERRAIN_SIZE = 40.0  # metres, square, centred at the origin
TERRAIN_SPACING = 0.25
TERRAIN_MAX_SLOPE_DEG = 41.0  # steepest face after scaling (<= 43 with margin)

# S-shaped path: Bezier control points (x, y) with free handles given as (left, right) offsets.
PATH_POINTS = (
    (-10.5, -7.5),
    (-3.5, -5.0),
    (0.0, 0.0),
    (3.5, 5.0),
    (10.5, 7.5),
)

# Hills placed relative to the path: (fraction of path length, lateral offset in m (+ = left of
# the walking direction), height sign, sigma). On the path they give along-path slopes both ways;
# about one sigma beside it, across-path slopes (a hill on the left: ground rising to the left).
PATH_HILLS = (
    (0.09, 0.0, 1.2, 1.7),
    (0.25, -1.7, 1.0, 1.7),
    (0.42, 1.7, 1.0, 1.7),
    (0.58, 0.0, 1.2, 1.7),
    (0.75, -1.7, 1.0, 1.7),
    (0.91, 1.7, 1.0, 1.7),
)
# Background hills away from the path: (x, y, height sign, sigma).
BACKGROUND_HILLS = (
    (-12.0, 8.0, 1.0, 3.5),
    (12.0, -9.0, 1.0, 3.5),
    (-6.0, 9.0, -0.7, 3.0),
    (6.0, -9.0, 0.8, 3.0),
    (14.0, 13.0, 0.6, 3.0),
    (-14.0, -13.0, 0.7, 3.0),
    (-15.0, 0.0, 0.8, 2.5),
    (15.0, 0.0, -0.6, 2.5),
)


# ------------------------------------------------------------------------------------ presets
def load_rig_preset():
    with open(preset_path("demo_rig.json")) as fh:
        return json.load(fh)


def load_walks_preset():
    with open(preset_path("demo_walks.json")) as fh:
        return json.load(fh)


# ---------------------------------------------------------------------------------------- rig
def _link(scene, ob):
    scene.collection.objects.link(ob)
    return ob


def make_active(ob):
    """`ob` the active object of the view layer and the only one selected."""
    view_layer = bpy.context.view_layer
    for other in list(view_layer.objects):
        other.select_set(False)
    view_layer.objects.active = ob
    ob.select_set(True)


def build_rig(scene, rig_data=None):
    """An armature object built from the rig preset (bones in armature space, no connections)."""
    rig_data = rig_data or load_rig_preset()
    name = rig_data.get("name", "Walker")
    arm = bpy.data.armatures.new(name)
    ob = _link(scene, bpy.data.objects.new(name, arm))
    make_active(ob)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        ebones = {}
        for b in rig_data["bones"]:
            eb = arm.edit_bones.new(b["name"])
            eb.head = b["head"]
            eb.tail = b["tail"]
            eb.roll = b.get("roll", 0.0)
            eb.use_connect = False
            ebones[b["name"]] = eb
        for b in rig_data["bones"]:
            if b.get("parent"):
                ebones[b["name"]].parent = ebones[b["parent"]]
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    for pb in ob.pose.bones:
        pb.rotation_mode = "QUATERNION"
    return ob


# -------------------------------------------------------------------------------------- walks
def cycle_action(ob, name, walk, channels, steps=1):
    """A cyclic walk Action for `ob` with a fake user, keyed `steps` times a frame from the preset
    walk's frame_start with `channels` [(bone, prop, index, values)]."""
    action, slot = actions.new_action(name, ob)
    action.use_fake_user = True
    bag = actions.channelbag(action, slot, create=True)
    for bone, prop, index, values in channels:
        frames = walk["frame_start"] + np.arange(len(values), dtype=np.float64) / steps
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'
        actions.write_fcurve(bag, path, index, frames, values, group=bone)
    action.frame_range = (walk["frame_start"], walk["frame_end"])
    action.use_frame_range = True
    action.use_cyclic = True
    return action


def assign_flat(ob, walks):
    """Give `ob` its flat walk to play, so the file opens with the rig walking in place."""
    flat = walks["flat"]
    actions.assign(ob, flat, actions.object_slot(flat, ob) or flat.slots[0])
    return walks


def build_walks(ob, walks_data=None):
    """One Action per role (one OBJECT slot each); the flat walk is assigned to `ob`."""
    walks_data = walks_data or load_walks_preset()
    return assign_flat(
        ob,
        {
            role: cycle_action(
                ob,
                w["name"],
                w,
                [(ch["bone"], ch["path"], ch["index"], np.asarray(ch["values"], float)) for ch in w["channels"]],
            )
            for role, w in ((r, walks_data["walks"][r]) for r in ROLES)
        },
    )


# ------------------------------------------------------------------------------------ terrain
_HILLS_CACHE = []


def hills():
    """All hills as (x, y, height sign, sigma), the path-relative ones resolved along the path."""
    if not _HILLS_CACHE:
        pts = path_samples(400)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        out = []
        for frac, off, a, sig in PATH_HILLS:
            k = int(np.searchsorted(arc, frac * arc[-1]))
            k = min(max(k, 1), len(pts) - 2)
            t = pts[k + 1] - pts[k - 1]
            t /= np.linalg.norm(t)
            left = np.array([-t[1], t[0]])
            cx, cy = pts[k] + off * left
            out.append((float(cx), float(cy), a, sig))
        _HILLS_CACHE.extend(out + list(BACKGROUND_HILLS))
    return list(_HILLS_CACHE)


def _hill_field(x, y):
    """Unscaled height and gradient of the hill sum at arrays x, y."""
    h = np.zeros_like(x)
    gx = np.zeros_like(x)
    gy = np.zeros_like(x)
    for cx, cy, a, sig in hills():
        dx, dy = x - cx, y - cy
        e = a * np.exp(-(dx * dx + dy * dy) / (2 * sig * sig))
        h += e
        gx -= e * dx / (sig * sig)
        gy -= e * dy / (sig * sig)
    return h, gx, gy


def _grid():
    n = int(round(TERRAIN_SIZE / TERRAIN_SPACING)) + 1
    c = np.linspace(-TERRAIN_SIZE / 2, TERRAIN_SIZE / 2, n)
    xx, yy = np.meshgrid(c, c, indexing="xy")  # xx[j, i] = c[i]
    return c, xx, yy


def _triangle_max_slope(z, spacing):
    """Steepest triangle (each grid quad split into two) of a height grid z[j, i], in degrees."""
    dzx0 = (z[:-1, 1:] - z[:-1, :-1]) / spacing
    dzy0 = (z[1:, :-1] - z[:-1, :-1]) / spacing
    dzx1 = (z[1:, 1:] - z[1:, :-1]) / spacing
    dzy1 = (z[1:, 1:] - z[:-1, 1:]) / spacing
    g = np.maximum(np.hypot(dzx0, dzy0), np.hypot(dzx1, dzy1))
    return math.degrees(math.atan(float(g.max())))


_TERRAIN_CACHE = []


def terrain_heights():
    """(coords, z grid, scale) of the demo terrain: hills scaled to TERRAIN_MAX_SLOPE_DEG."""
    if _TERRAIN_CACHE:
        return _TERRAIN_CACHE[0]
    c, xx, yy = _grid()
    h, _, _ = _hill_field(xx, yy)
    target = TERRAIN_MAX_SLOPE_DEG
    scale = 1.0
    for _ in range(3):  # the discrete slope is nearly linear in scale; refine a few times
        s = _triangle_max_slope(h * scale, TERRAIN_SPACING)
        scale *= math.tan(math.radians(target)) / math.tan(math.radians(s))
    _TERRAIN_CACHE.append((c, h * scale, scale))
    return _TERRAIN_CACHE[0]


def terrain_height_at(x, y):
    """Analytic height of the demo terrain (smooth field, not the triangulated mesh)."""
    _, _, scale = terrain_heights()
    h, _, _ = _hill_field(np.asarray(x, float), np.asarray(y, float))
    return h * scale


def height_field(scene, name, coords, z, triangles=False):
    """A mesh object of quads (or of triangles, a quad's two along its 0-2 diagonal, as a scan's) over
    the square grid coords x coords, z[j, i] at (coords[i], coords[j]), written in bulk."""
    n = len(coords)
    xx, yy = np.meshgrid(coords, coords, indexing="xy")
    verts = np.column_stack([xx.ravel(), yy.ravel(), z.ravel()]).astype(np.float32)
    j, i = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v0 = (j * n + i).ravel()
    faces = np.column_stack([v0, v0 + 1, v0 + 1 + n, v0 + n]).astype(np.int32)  # CCW from +Z
    if triangles:
        faces = faces[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3)
    size = faces.shape[1]
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, size, dtype=np.int32))
    mesh.polygons.foreach_set("loop_total", np.full(len(faces), size, dtype=np.int32))
    mesh.update(calc_edges=True)
    mesh.validate()
    return _link(scene, bpy.data.objects.new(name, mesh))


def build_terrain(scene, name="Terrain"):
    c, z, _ = terrain_heights()
    return height_field(scene, name, c, z)


# --------------------------------------------------------------------------------------- path
def _path_handles():
    """Catmull-Rom-like handles (left, right) for PATH_POINTS, as 2D arrays."""
    p = np.array(PATH_POINTS, float)
    tang = np.zeros_like(p)
    tang[1:-1] = (p[2:] - p[:-2]) / 2
    tang[0] = p[1] - p[0]
    tang[-1] = p[-1] - p[-2]
    return p, p - tang / 3, p + tang / 3


def path_samples(n_per_segment=64):
    """Points of the demo path's Bezier, in 2D (for planning and checks)."""
    p, left, right = _path_handles()
    out = []
    for k in range(len(p) - 1):
        t = np.linspace(0, 1, n_per_segment, endpoint=(k == len(p) - 2))[:, None]
        a, b, cc, d = p[k], right[k], left[k + 1], p[k + 1]
        out.append((1 - t) ** 3 * a + 3 * (1 - t) ** 2 * t * b + 3 * (1 - t) * t**2 * cc + t**3 * d)
    return np.concatenate(out)


def build_path(scene, name="Path"):
    p, left, right = _path_handles()
    z = terrain_height_at(p[:, 0], p[:, 1]) + 0.05
    zl = terrain_height_at(left[:, 0], left[:, 1]) + 0.05
    zr = terrain_height_at(right[:, 0], right[:, 1]) + 0.05
    cu = bpy.data.curves.new(name, "CURVE")
    cu.dimensions = "3D"
    sp = cu.splines.new("BEZIER")
    sp.bezier_points.add(len(p) - 1)
    for k, bp in enumerate(sp.bezier_points):
        bp.handle_left_type = "FREE"
        bp.handle_right_type = "FREE"
        bp.co = (p[k, 0], p[k, 1], z[k])
        bp.handle_left = (left[k, 0], left[k, 1], zl[k])
        bp.handle_right = (right[k, 0], right[k, 1], zr[k])
    return _link(scene, bpy.data.objects.new(name, cu))


# --------------------------------------------------------------------------------------- demo
def _look_at(ob, target):
    from mathutils import Vector

    d = Vector(target) - ob.location
    ob.rotation_euler = d.to_track_quat("-Z", "Y").to_euler()


def build_demo(scene=None):
    scene = scene or bpy.context.scene
    scene.render.fps = 25
    scene.render.fps_base = 1.0
    scene.frame_start = 1
    scene.frame_end = 250
    rig = build_rig(scene, load_rig_preset())
    walks = build_walks(rig, load_walks_preset())
    terrain = build_terrain(scene)
    path = build_path(scene)

    cam_data = bpy.data.cameras.new("Camera")
    cam = _link(scene, bpy.data.objects.new("Camera", cam_data))
    cam.location = (18.0, -26.0, 16.0)
    _look_at(cam, (0.0, 0.0, 0.0))
    cam_data.lens = 30.0
    scene.camera = cam

    sun_data = bpy.data.lights.new("Sun", "SUN")
    sun_data.energy = 3.0
    sun = _link(scene, bpy.data.objects.new("Sun", sun_data))
    sun.location = (0.0, 0.0, 20.0)
    sun.rotation_euler = (math.radians(40.0), 0.0, math.radians(30.0))
    return dict(armature=rig, terrain=terrain, path=path, walks=walks)
