"""Blender data into arrays: the rig, the base walks' channels, the terrain and the path."""

import functools
import re
from typing import NamedTuple

import bpy
import numpy as np
from mathutils import Vector, geometry

from ..core.corridor import Corridor
from ..core.errors import WalkerError
from ..core.fk import INHERIT_SCALE, Rig
from ..core.path import Route
from ..core.pose import DEFAULTS, PROPS
from ..core.terrain import Ground, Loader, check_finite
from . import actions

_POSE_PATH = re.compile(r'^pose\.bones\["((?:[^"\\]|\\.)*)"\]\.(\w+)$')
MAX_TRANSFORM = 1e8  # metres (or a scale): larger world matrix entries are refused
BEZIER_RESOLUTION = 64  # points per Bezier segment: keeps the route within a millimetre of the curve
PAIRS = 65536  # loop triangles' pairs _two_a_face checks at a time: small temporaries
HAIR = 1e-5  # of a coordinate's size: far past float32's rounding of it and of a ray's hit on it


HANDLING = []  # the depsgraph a frame-change handler was given, while it runs


def depsgraph():
    """The evaluated depsgraph: inside a frame-change handler, the one it was given (asking Blender
    there updates the depsgraph during its own update, which crashes Blender 4.5 and 5.0 when an
    Action was assigned or unassigned before the frame change)."""
    return HANDLING[-1] if HANDLING else bpy.context.evaluated_depsgraph_get()


def check_object(ob, kind, role):
    """`ob` must exist and be of Blender type `kind` ('ARMATURE', 'MESH', 'CURVE')."""
    if ob is None:
        raise WalkerError(f"no {role} object given")
    if ob.type != kind:
        raise WalkerError(
            f"{role} '{ob.name}' is {_a(ob.type.lower())}, not {_a(kind.lower())}; pick {_a(kind.lower())} object"
        )
    m = np.array(ob.evaluated_get(depsgraph()).matrix_world)
    if not np.isfinite(m).all():
        raise WalkerError(
            f"{role} '{ob.name}' has NaN or infinite values in its transform; fix its location, rotation and scale"
        )
    if np.abs(m).max() > MAX_TRANSFORM:
        raise WalkerError(
            f"{role} '{ob.name}' has values past {MAX_TRANSFORM:g} in its transform (Blender keeps "
            f"an infinite value as ±3.4e+38); fix its location, rotation and scale"
        )
    if kind == "ARMATURE":
        det = np.linalg.det(m[:3, :3])
        if abs(det) < 1e-12:
            raise WalkerError(f"{role} '{ob.name}' is scaled to zero; give it a non-zero scale")
        if det < 0:
            raise WalkerError(
                f"{role} '{ob.name}' has a negative scale (it is mirrored); apply the scale or make it positive"
            )
    elif np.linalg.svd(m[:2, :3], compute_uv=False).min() < 1e-9:  # flat in Z is fine, not in X or Y
        raise WalkerError(f"{role} '{ob.name}' is scaled to zero in X or Y; give it a non-zero scale")


def _a(noun):
    """'a mesh', 'an armature'."""
    return f"{'an' if noun[:1] in 'aeiou' else 'a'} {noun}"


def rig(ob):
    """The armature's bones, parents first, with their rest matrices and current pose values."""
    bones = list(ob.data.bones)
    order, seen = [], set()

    def visit(b):
        if b.name not in seen:
            if b.parent:
                visit(b.parent)
            seen.add(b.name)
            order.append(b)

    for b in bones:
        visit(b)
    names = [b.name for b in order]
    index = {n: i for i, n in enumerate(names)}
    pbs = [ob.pose.bones[n] for n in names]
    current = {
        p: np.array([list(getattr(pb, p)) for pb in pbs], dtype=float).reshape(len(pbs), len(DEFAULTS[p]))
        for p in PROPS
    }
    return Rig(
        names=names,
        parents=np.array([index[b.parent.name] if b.parent else -1 for b in order], dtype=int),
        rest=np.array([np.array(b.matrix_local) for b in order]).reshape(-1, 4, 4),
        lengths=np.array([b.length for b in order]),
        connected=np.array([b.use_connect for b in order], dtype=bool),
        inherit_rotation=np.array([b.use_inherit_rotation for b in order], dtype=bool),
        inherit_scale=[b.inherit_scale for b in order],
        local_location=np.array([b.use_local_location for b in order], dtype=bool),
        modes=[pb.rotation_mode for pb in pbs],
        current=current,
    )


def check_chain(ob, rig, bones):
    """Refuse what Walker's FK does not model on the bones that place the heel and toe points."""
    chain = [rig.names[b] for b in rig.chain(bones)]
    for name in chain:
        pb = ob.pose.bones[name]
        live = [c.name for c in live_constraints(pb)]
        if live:
            raise WalkerError(
                f"bone '{name}' of armature '{ob.name}' has constraints ({', '.join(live)}) that place the feet; "
                f"Walker evaluates keyed channels only: bake the constraints into the walks or mute them"
            )
        if ob.data.bones[name].inherit_scale not in INHERIT_SCALE:
            raise WalkerError(
                f"bone '{name}' of armature '{ob.name}' inherits scale as {ob.data.bones[name].inherit_scale}; "
                f"Walker supports {', '.join(INHERIT_SCALE)}: change its Inherit Scale"
            )
    driven = {fc.data_path for fc in (ob.animation_data.drivers if ob.animation_data else ())}
    for name in chain:
        prefix = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
        if any(p.startswith(prefix) for p in driven):
            raise WalkerError(
                f"bone '{name}' of armature '{ob.name}' has drivers on its transform; "
                f"Walker evaluates keyed channels only: remove or bake the drivers"
            )


OBJECT_TRANSFORM = (
    "location",
    "rotation_euler",
    "rotation_quaternion",
    "rotation_axis_angle",
    "rotation_mode",
    "scale",
    "delta_location",
    "delta_rotation_euler",
    "delta_rotation_quaternion",
    "delta_scale",
)  # the armature object's properties that place it: Walker keys some and models the rest as they are
UNIFORM = 1e-5  # relative spread of an object's scale axes still taken as one scale (float32 rounding)


def check_rig_object(ob):
    """Refuse what moves the armature object as Blender plays it beyond what Walker models: its keyed
    location and rotation, its current scale and delta transforms, and the pose its Action keys."""
    live = [f"{_CONSTRAINT_TYPES[c.type]} '{c.name}'" for c in live_constraints(ob)]
    if live:
        raise WalkerError(
            f"armature '{ob.name}' has object constraints ({', '.join(live)}) that move it as Blender "
            f"plays the bake; apply, mute or remove them first"
        )
    ad = ob.animation_data
    drivers = ad.drivers if ad else ()
    driven = [f"{fc.data_path}[{fc.array_index}]" for fc in drivers if fc.data_path in OBJECT_TRANSFORM]
    if driven:
        raise WalkerError(
            f"armature '{ob.name}' has drivers on its transform ({', '.join(driven)}); Walker keys its "
            f"location and rotation itself: remove or bake the drivers"
        )
    if ad:
        _check_nla(ob, ad)
    if ob.data.pose_position == "REST":
        raise WalkerError(
            f"armature '{ob.name}' is set to Rest Position, so Blender plays its rest pose and not the "
            f"bake; set its Armature > Pose Position to Pose Position first"
        )
    if ob.hide_viewport:
        raise WalkerError(
            f"armature '{ob.name}' is disabled in viewports, so Blender does not play its pose; "
            f"enable it (Object > Visibility > Show in Viewports) first"
        )
    view_layer = bpy.context.view_layer
    if not _evaluated_in(view_layer.layer_collection, ob):
        raise WalkerError(
            f"armature '{ob.name}' is in no collection view layer '{view_layer.name}' evaluates (each is "
            f"excluded or disabled in viewports), so Blender does not play its pose; include and enable one first"
        )
    scale = np.array(ob.matrix_basis.to_scale())
    if np.ptp(scale) > UNIFORM * scale.max():
        raise WalkerError(
            f"armature '{ob.name}' has a non-uniform scale ({', '.join(f'{v:.4g}' for v in scale)}); "
            f"apply it (Object > Apply > Scale) or make it uniform"
        )


def check_not_generated(ob):
    """Refuse a rig Rigify generated that no rig preset drives (blender/driven.find_drive): its ORG- and
    DEF- bones follow its controls through constraints and drivers, which Walker's FK does not model,
    and a bake must stay on the controls animators key."""
    if "rig_id" in ob.data:  # Rigify stamps every rig it generates, and no metarig, with its rig_id
        raise WalkerError(
            f"armature '{ob.name}' is a rig Rigify generated, but it lacks bones the 'Rigify generated' rig "
            f"preset drives it by (its controls foot_ik, thigh_fk, torso and its ORG- leg bones); generate "
            f"it again with this Blender's Rigify, or write a rig preset for it (presets/rigs/README.md)"
        )


def _evaluated_in(layer_collection, ob):
    """Whether `ob` is in a collection under `layer_collection` that is, all the way up, neither
    excluded from the view layer nor disabled in viewports: those objects alone Blender evaluates."""
    if layer_collection.exclude or layer_collection.collection.hide_viewport:
        return False
    return ob in layer_collection.collection.objects[:] or any(
        _evaluated_in(child, ob) for child in layer_collection.children
    )


_CONSTRAINT_TYPES = {e.identifier: e.name for e in bpy.types.Constraint.bl_rna.properties["type"].enum_items}


def live_constraints(owner):
    """The constraints of an object or pose bone that act as Blender plays: enabled, influence > 0."""
    return [c for c in owner.constraints if c.enabled and c.influence > 0]


def _check_nla(ob, ad):
    """Refuse an NLA stack that plays with the armature's Action (in Blender's own rules, checked on
    4.5 to 5.3: a solo track plays instead of the Action, even muted or empty; an unmuted track with an
    unmuted strip plays under it, for the channels the Action leaves out or at its influence and
    blend; muted tracks, or the NLA turned off, leave the Action alone at any influence and blend)."""
    if ad.use_tweak_mode:
        editing = f" of Action '{ad.action.name}'" if ad.action else ""
        raise WalkerError(
            f"armature '{ob.name}' is in NLA tweak mode, editing a strip{editing}; "
            "leave tweak mode (Tab in the NLA editor) first"
        )
    if not ad.use_nla:
        return
    solo = [t.name for t in ad.nla_tracks if t.is_solo]
    if solo:
        raise WalkerError(
            f"armature '{ob.name}' has a solo NLA track ({', '.join(solo)}), so Blender plays it instead "
            f"of the baked Action; turn its solo off first"
        )
    playing = [t.name for t in ad.nla_tracks if not t.mute and any(not s.mute for s in t.strips)]
    if playing:
        raise WalkerError(
            f"armature '{ob.name}' has NLA tracks ({', '.join(playing)}) that play with its Action as "
            f"Blender plays the bake; mute the tracks or delete them first"
        )


def walk_curves(action, ob, role):
    """{(bone, prop, index): F-curve} of the pose-bone transform channels `action` keys for `ob`."""
    if action is None:
        raise WalkerError(f"no Action given for the {role} walk")
    slot = actions.object_slot(action, ob)
    if slot is None and len(action.slots) > 1:
        raise WalkerError(
            f"Action '{action.name}' ({role} walk) has {len(action.slots)} slots and none is "
            f"assigned to or named after armature '{ob.name}'; rename the slot meant for this rig"
        )
    bag = actions.channelbag(action, slot) if slot else None
    found, foreign, bones = {}, set(), set(ob.pose.bones.keys())
    for fc in bag.fcurves if bag else ():
        bone, prop = _pose_channel(fc)
        if prop not in PROPS or len(fc.keyframe_points) == 0:
            continue
        if bone in bones:
            found[(bone, prop, fc.array_index)] = fc
        else:
            foreign.add(bone)
    if not any(len(fc.keyframe_points) for fc in (bag.fcurves if bag else ())):
        raise WalkerError(
            f"Action '{action.name}' ({role} walk) has no keys; key a walk cycle in it or pick another Action"
        )
    if not found:
        raise WalkerError(
            f"Action '{action.name}' ({role} walk) has no keyed channels for the bones of armature "
            f"'{ob.name}'; pick a walk made for this rig"
        )
    return found, sorted(foreign)


def check_keys(action, role, curves):
    """Refuse a key or handle of a walk's channels that is NaN, infinite or past MAX_TRANSFORM (Blender
    evaluates such a channel to NaN or infinity), naming the Action, the channel and the key's frame:
    the first channel with one, and in it its keys before its handles. Checked over all the channels
    at once (a check for each of a rig's hundreds of channels cost more than reading them). Returns
    {key: its keys' (frame, value) pairs, flat float32}, for key_span and CurveSampler to read no more."""
    fcurves, got = list(curves.values()), {prop: key_values(curves, prop) for prop in KEY_PARTS}
    sizes = np.array([len(co) for co in got["co"].values()])
    starts = np.cumsum(sizes) - sizes
    flat = {prop: np.concatenate([np.zeros(0, dtype=np.float32), *got[prop].values()]) for prop in KEY_PARTS}
    bad = {prop: ~(np.abs(flat[prop]) <= MAX_TRANSFORM) for prop in KEY_PARTS}  # NaN compares false
    anywhere = np.logical_or.reduce(list(bad.values()))
    if not anywhere.any():
        return got["co"]
    c = int(np.searchsorted(starts, np.argmax(anywhere), side="right")) - 1  # the first channel with one
    span = slice(starts[c], starts[c] + sizes[c])
    prop = next(p for p in KEY_PARTS if bad[p][span].any())  # in it, its keys before its handles
    at = starts[c] + int(np.argmax(bad[prop][span]))
    fc = fcurves[c]
    raise WalkerError(
        f"Action '{action.name}' ({role} walk) has a {KEY_PARTS[prop]} of {flat[prop][at]:g} at frame "
        f"{flat['co'][at // 2 * 2]:g} in {fc.data_path}[{fc.array_index}]; Walker takes "  # (x, y) pairs
        f"keys and handles within ±{MAX_TRANSFORM:g}: fix or delete that key"
    )


KEY_PARTS = {"co": "key", "handle_left": "key's left handle", "handle_right": "key's right handle"}


def key_values(curves, prop="co"):
    """{key: its F-curve's keys' `prop` (KEY_PARTS), (x, y) pairs flat, float32}, each read in bulk."""
    out = {}
    for k, fc in curves.items():
        out[k] = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get(prop, out[k])
    return out


def key_span(curves, keys=None):
    """(first, last) frame the walk's channels are keyed over, leaving out channels a Cycles modifier
    repeats (they hold nowhere); None when every channel repeats. `keys`: check_keys's, if at hand."""
    held = [k for k, fc in curves.items() if not any(m.type == "CYCLES" and not m.mute for m in fc.modifiers)]
    if not held:
        return None
    keys = key_values(curves) if keys is None else keys
    return float(min(keys[k][0] for k in held)), float(max(keys[k][-2] for k in held))


def playable_frames():
    """(first, last): the frames Blender plays (`frame_set` clamps to Scene.frame_current's range,
    which reaches below the scene's own frame_start minimum of 0)."""
    current = bpy.types.Scene.bl_rna.properties["frame_current"]
    return current.hard_min, current.hard_max


def keys_rig(action, ob):
    """Whether `action` keys any pose bone of armature `ob` (for pickers: only walks for this rig)."""
    if ob is None or ob.type != "ARMATURE":
        return False
    slot = actions.object_slot(action, ob)
    bag = actions.channelbag(action, slot) if slot else None
    bones = set(ob.pose.bones.keys())
    return any(_pose_channel(fc)[0] in bones for fc in (bag.fcurves if bag else ()))


def _pose_channel(fc):
    """(bone name, property) of a pose-bone F-curve, or (None, None)."""
    return _pose_path(fc.data_path)


@functools.lru_cache(maxsize=4096)  # the five walks of a rig key the same paths
def _pose_path(data_path):
    m = _POSE_PATH.match(data_path)
    if not m:
        return None, None
    return m.group(1).replace('\\"', '"').replace("\\\\", "\\"), m.group(2)


KEY_GAP = 0.001  # frames: keys at least this far apart are told apart by Blender's search (0.0001)


class CurveSampler:
    """F-curves {key: F-curve} evaluated at any frames as `fc.evaluate` evaluates them.

    Blender evaluates at a single-precision frame, and at a key's own frame returns the key's value
    itself, whatever the interpolation (its search for the segment stops on a key within 0.0001
    frames; an end key extrapolates by nothing). So at frames that round to a key's, the values are
    the keys' own, read in bulk once; elsewhere, and on any curve whose modifiers could change them
    or whose keys are not strictly KEY_GAP apart, `fc.evaluate` gives them. A walk sampled at its
    own key frames (the flat walk, whose cycle the bake plays) needs no evaluation at all.
    """

    def __init__(self, curves, keys=None):
        """`keys`: check_keys's, if at hand."""
        self.curves, by_frames = curves, {}
        keys = key_values(curves) if keys is None else keys
        for k, fc in curves.items():
            co = keys[k]
            if len(co) == 0 or len(fc.modifiers):
                continue
            group = by_frames.setdefault(co[0::2].tobytes(), (co[0::2], [], []))
            group[1].append(k)
            group[2].append(co[1::2])
        self.groups = [
            (frames, ks, np.array(vs, dtype=float))
            for frames, ks, vs in by_frames.values()
            if len(frames) == 1 or (frames[1:] - frames[:-1]).min() >= KEY_GAP
        ]

    def __call__(self, times):
        times = np.asarray(times, dtype=float)
        at32 = times.astype(np.float32)  # the frames Blender evaluates at
        out = {}
        for frames, ks, values in self.groups:
            at = np.minimum(np.searchsorted(frames, at32), len(frames) - 1)
            exact = frames[at] == at32
            got = np.empty((len(ks), len(times)))
            got[:, exact] = values[:, at[exact]]
            rest = times[~exact].tolist()  # Python floats: evaluate() takes them fastest
            for k, row in zip(ks, got):
                if rest:
                    row[~exact] = list(map(self.curves[k].evaluate, rest))
                out[k] = row
        if len(out) < len(self.curves):
            listed = times.tolist()
            for k, fc in self.curves.items():
                if k not in out:
                    out[k] = np.array(list(map(fc.evaluate, listed)), dtype=float)
        return {k: out[k] for k in self.curves}


def ground(ob, depsgraph, route=None, half_width=None):
    """The terrain as a BVH tree of its evaluated (modifiers applied) world-space triangles, with the
    normals its face corners shade with (flat faces and sharp edges keep their face's normal).

    With a `route`, only the faces near the core.corridor.Corridor of `half_width` around it are taken
    (_corridor_ground), and of those only the triangles under the points a bake casts are built into
    trees: the same answers under the walker, at a fraction of the cost on a large terrain. The last
    terrain read is kept: when the evaluated mesh has the very same vertex positions, face corners,
    face starts and normals (its triangles and their shading follow from those), the same world matrix
    and the same corridor, it is reused, with the triangles loaded so far. Those are read as whole
    arrays, far faster than the triangles.
    """
    check_object(ob, "MESH", "terrain")
    ob_eval = ob.evaluated_get(depsgraph)
    me = ob_eval.to_mesh()
    try:
        faces = _mesh_fingerprint(me)
        corridor = (
            None if route is None or not len(faces.starts) else Corridor(route, half_width)
        )  # no faces: Ground refuses it
        key = (ob.name, np.array(ob_eval.matrix_world), *faces, *_corridor_key(corridor))
        cached = _GROUND.get("last")
        if (
            cached is not None
            and len(cached[0]) == len(key)
            and all(a == b if isinstance(a, str) else np.array_equal(a, b) for a, b in zip(cached[0], key))
        ):
            return cached[1].fresh()  # the very same triangles: the trees are reused, nothing counted
        _GROUND.clear()  # the last terrain's arrays go before this one's are built
        ngons = _ngon_triangles(me, faces)
    finally:
        ob_eval.to_mesh_clear()
    m = key[1]
    if corridor is None:
        pos = faces.pos.reshape(-1, 3)
        verts = _world(pos, m)
        result = Ground(
            verts, *_triangles(faces, ngons, np.linalg.inv(m[:3, :3])), name=ob.name, span=_span(ob.name, pos, m)
        )
    else:
        result = _corridor_ground(ob.name, faces, ngons, m, corridor)
    _GROUND["last"] = (key, result)
    return result.fresh()


def _world(pos, m):
    """(N, 3) world positions of float32 local positions `pos` under float32 matrix `m` (as mathutils
    gives it), worked out in float32 and given in float64."""
    return (pos @ m[:3, :3].T + m[:3, 3]).astype(float)


def _span(name, pos, m):
    """The terrain's lowest and highest world height, from its float32 positions."""
    z = pos @ m[2, :3] + m[2, 3]
    check_finite(name, z)
    return float(z.min()), float(z.max())


def _corridor_ground(name, faces, ngons, m, corridor):
    """A Ground on `corridor` whose triangles load as rays reach its cells (core.terrain.Trees).

    Only the faces within the corridor widened by the largest face and a cell are kept, as a mesh of
    their own (_submesh): a load takes faces in the corridor, and every vertex of those has all its
    faces, so its smooth normal, among the kept. A load takes the faces whose bounds, widened by
    HAIR of the coordinates' size, overlap its cells: a ray's float32 hit lies within that of them.
    """
    with np.errstate(invalid="ignore", over="ignore"):  # checked next
        world = m[:3, :3] @ faces.pos.reshape(-1, 3).T + m[:3, 3:]  # a row per axis: far faster to make and to read
    check_finite(name, world)
    xy, span = world[:2], (float(world[2].min()), float(world[2].max()))
    sub, sub_ngons, ids = _submesh(faces, ngons, corridor.near(xy, faces.corners, faces.starts, faces.size))
    xy = xy.take(ids, axis=1)  # take: thrice the speed of fancy indexing here
    eps = HAIR * (1.0 + float(np.abs(xy).max(initial=0.0)))
    lo, hi = corridor.ranges(xy, sub.corners, sub.starts, sub.size, eps)
    verts, inverse = _world(sub.pos.reshape(-1, 3), m), np.linalg.inv(m[:3, :3])

    overlapping = corridor.overlapping(lo, hi)

    def load(cells):
        split = _split(sub, sub_ngons, overlapping(cells))
        return split[:, :3], split

    def whole():
        return (_world(faces.pos.reshape(-1, 3), m), *_triangles(faces, ngons, inverse))

    loader = Loader(corridor, load, lambda split: _shaded(sub, split, inverse), whole)
    return Ground(verts, (), name=name, loader=loader, span=span, ids=ids)


def _submesh(faces, ngons, chosen):
    """The faces `chosen` (a mask) as a mesh of their own: its Faces, its ngons' triangles (as
    _ngon_triangles) and the index in the mesh of each of its vertices."""
    pos, corners, starts, size, domain, normals = faces
    which = np.flatnonzero(chosen)
    if size:  # faces of one size (a grid's quads, a scan's triangles): a face's corners are a row
        begin = np.arange(0, size * len(which), size, dtype=np.int32)
        taken = (which[:, None] * size + np.arange(size)).ravel() if domain == "CORNER" else None
        verts = corners.reshape(-1, size).take(which, axis=0).ravel()
    else:
        sizes = faces.sizes(which)
        begin = (np.cumsum(sizes) - sizes).astype(np.int32)
        taken = np.repeat(starts[which] - begin, sizes) + np.arange(int(sizes.sum()))  # their corners in the mesh
        verts = corners[taken]
    used = np.zeros(len(pos) // 3, dtype=bool)
    used[verts] = True
    ids, local = np.flatnonzero(used), np.empty(len(used), dtype=np.int32)
    local[ids] = np.arange(len(ids), dtype=np.int32)  # each kept vertex's index among them
    shading = normals.reshape(-1, 3)[taken].ravel() if domain == "CORNER" else normals
    sub = Faces(pos.reshape(-1, 3).take(ids, axis=0).ravel(), local[verts], begin, size, domain, shading)
    if ngons is None:
        return sub, None, ids
    loops, face = ngons
    keep = chosen[face]
    at = np.searchsorted(which, face[keep])
    return sub, (loops[keep] - (starts[face[keep]] - begin[at])[:, None], at), ids


_GROUND = {}  # the last terrain read: (its fingerprint, its Ground); re-bakes of the same triangles skip the tree


def _corridor_key(corridor):
    return () if corridor is None else (corridor.origin, np.array([corridor.cell]), corridor.marked)


class Faces(NamedTuple):
    """A mesh's faces: float32 vertex positions (3N,), int32 face corners' vertices and face starts, the
    corners every face has (0 where they differ), the normals' domain and float32 corner normals
    (empty unless that is CORNER)."""

    pos: np.ndarray
    corners: np.ndarray
    starts: np.ndarray
    size: int
    domain: str
    normals: np.ndarray

    def sizes(self, chosen):
        """The corner counts of faces `chosen` (indices)."""
        if self.size:
            return np.full(len(chosen), self.size, dtype=self.starts.dtype)
        after = chosen + 1  # the next face's start, or the corners' end: no copy of a large mesh's starts
        last = len(self.starts) - 1
        ends = np.where(after <= last, self.starts[np.minimum(after, last)], len(self.corners))
        return ends - self.starts[chosen]


def _mesh_fingerprint(me):
    """The Faces of a mesh.

    Positions and corners are attributes, read whole; a mesh without them (none Walker supports) is
    read through its vertices and loops instead. A mesh shaded smooth or flat alone (`normals_domain`
    POINT or FACE) shades with normals its positions and faces give, worked out for the corridor's
    faces alone (_shading): asking Blender for them would work them out over the whole mesh. Only a
    mesh with sharp edges, some faces flat, ngons or custom normals (on any domain: Set Mesh Normal
    stores them on points or faces too, where `normals_domain` says POINT or FACE) has its corner
    normals read; the others' are empty.
    """
    pos = _bulk(
        me,
        ("position", "FLOAT_VECTOR", "POINT", "vector"),
        (me.vertices, "co"),
        np.empty(len(me.vertices) * 3, dtype=np.float32),
    )  # Blender's own types: read in bulk
    corners = np.empty(len(me.loops), dtype=np.int32)
    starts, most = _face_starts(me, corners)  # first, into the corners' memory: no second buffer of fresh pages
    _bulk(me, (".corner_vert", "INT", "CORNER", "value"), (me.loops, "vertex_index"), corners)
    ngons = most > 4  # Newell's normal of an ngon is Blender's to give
    custom = "custom_normal" in me.attributes  # normals set, not worked out from the positions
    domain = "CORNER" if ngons or custom else me.normals_domain
    normals = np.empty(len(me.corner_normals) * 3 if domain == "CORNER" else 0, dtype=np.float32)
    if domain == "CORNER":  # flat faces beside smooth ones, sharp edges, custom normals: Blender's own
        me.corner_normals.foreach_get("vector", normals)
    return Faces(pos, corners, starts, most if len(corners) == most * len(starts) else 0, domain, normals)


def _face_starts(me, scratch):
    """((F,) int32 index of each face's first corner, the most corners a face has): a mesh of three
    corners a face has triangles alone; the others' from the face of each of Blender's loop triangles
    (a face of n corners has n - 2), read whole, where face starts are handed over one by one (0.13 s
    on 2,000,000 faces), into int32 `scratch` (as many as the corners, more than the triangles)."""
    if len(me.loops) == 3 * len(me.polygons):  # a face has 3 corners at least: all are triangles
        return np.arange(0, len(me.loops), 3, dtype=np.int32), 3
    face = scratch[: len(me.loop_triangle_polygons)]
    me.loop_triangle_polygons.foreach_get("value", face)
    if len(face) == 2 * len(me.polygons) and _two_a_face(face):
        return np.arange(0, len(me.loops), 4, dtype=np.int32), 4  # all are quads
    sizes = np.bincount(face, minlength=len(me.polygons)) + 2
    starts = np.zeros(len(sizes), dtype=np.int32)
    np.cumsum(sizes[:-1], out=starts[1:])
    return starts, int(sizes.max())


def _two_a_face(face):
    """Whether loop triangles' faces `face` run 0, 0, 1, 1, 2, 2...: every face a quad. A pair at a
    time as one int64 (f, f: f * (2**32 + 1), whatever the byte order), PAIRS at a time."""
    pairs = face.view(np.int64)
    for start in range(0, len(pairs), PAIRS):
        block = pairs[start : start + PAIRS]
        if not np.array_equal(block, np.arange(start, start + len(block), dtype=np.int64) * (2**32 + 1)):
            return False
    return True


def _ngon_triangles(me, faces):
    """(loops (T, 3), face (T,)) of the triangles Blender splits faces of five corners or more into;
    None when the mesh has none (its triangles and quads are split in numpy, _triangles)."""
    if faces.domain != "CORNER":  # ngons shade by corner
        return None
    ngon = faces.sizes(np.arange(len(faces.starts))) > 4
    if not ngon.any():
        return None
    me.calc_loop_triangles()
    loops = np.empty(len(me.loop_triangles) * 3, dtype=np.int32)
    me.loop_triangles.foreach_get("loops", loops)
    face = np.empty(len(me.loop_triangles), dtype=np.int32)
    me.loop_triangles.foreach_get("polygon_index", face)
    big = ngon[face]
    return loops.reshape(-1, 3)[big], face[big]


def _triangles(faces, ngons, inverse, kept=None):
    """(vertex indices (T, 3), world corner normals (T, 3, 3)) of the faces `kept` (_split)."""
    split = _split(faces, ngons, kept)
    return split[:, :3], _shaded(faces, split, inverse)


def _split(faces, ngons, kept=None):
    """(T, 7) int32: per triangle of the faces `kept` (a mask; all when None), its vertex indices, its
    face and its corners, split as Blender's loop_triangles split them: a quad along its 0-2 diagonal
    unless that folds it (then along 1-3, Blender's is_quad_flip_v3_first_third_fast), a larger face as
    read. The triangles come first, then the quads' first and second halves, then the larger faces'."""
    pos, corners, starts = faces[:3]
    chosen = np.arange(len(starts)) if kept is None else np.flatnonzero(kept)
    sizes = faces.sizes(chosen)
    tri, quad = chosen[sizes == 3], chosen[sizes == 4]
    s = starts[quad][:, None]
    p = pos.reshape(-1, 3).take(corners[s + np.arange(4)], axis=0)  # local float32 positions, as Blender tests them
    d13 = p[:, 2] - p[:, 0]
    flip = (np.cross(p[:, 1] - p[:, 0], d13) * np.cross(p[:, 3] - p[:, 0], d13)).sum(axis=1) > 0
    first = s + np.where(flip[:, None], [0, 1, 3], [0, 1, 2])
    second = s + np.where(flip[:, None], [1, 2, 3], [0, 2, 3])
    loops = [starts[tri][:, None] + np.arange(3), first, second]
    face = [tri, quad, quad]
    if ngons is not None:
        big = slice(None) if kept is None else kept[ngons[1]]
        loops.append(ngons[0][big])
        face.append(ngons[1][big])
    loops, face = np.concatenate(loops), np.concatenate(face)
    return np.column_stack([corners[loops], face, loops]).astype(np.int32)


def _shaded(faces, split, inverse):
    """(T, 3, 3) world corner normals of triangles `split` (rows of _split), by the inverse
    transpose of the world matrix (`inverse`, its 3x3's inverse)."""
    shading = _shading(faces, split[:, :3], split[:, 3], split[:, 4:]) @ inverse
    shading /= np.maximum(np.linalg.norm(shading, axis=1, keepdims=True), 1e-12)
    return shading.reshape(-1, 3, 3)


def _shading(faces, vert, face, loops):
    """(T * 3, 3) local normals the corners of triangles (vertex indices `vert`, faces `face`, corners
    `loops`) shade with: Blender's corner normals where it was asked for them, else the smooth mesh's
    vertex normals or the flat mesh's face normals, worked out here as Blender does."""
    if faces.domain == "CORNER":
        return faces.normals.reshape(-1, 3)[loops.ravel()].astype(float)
    if faces.domain == "FACE":
        which, at = np.unique(face, return_inverse=True)
        return np.repeat(_face_normals(faces, which)[at.ravel()], 3, axis=0)
    return _vertex_normals(faces, vert.ravel())


def _face_normals(faces, which):
    """(F, 3) normals of triangles and quads `which` as Blender's face_normal_calc works them out:
    Newell's sum, from the last corner round, in float32."""
    pos, corners, starts = faces[:3]
    p = pos.reshape(-1, 3)
    sizes = faces.sizes(which)
    normal = np.zeros((len(which), 3), dtype=np.float32)
    for size in (3, 4):
        these = sizes == size
        ring = [p.take(corners[starts[which[these]] + k], axis=0) for k in range(size)]
        yzx, zxy = [r[:, [1, 2, 0]] for r in ring], [r[:, [2, 0, 1]] for r in ring]
        total = np.zeros((len(ring[0]), 3), dtype=np.float32)
        for k in range(size):  # from the last corner round, as Blender sums them
            total += (yzx[k - 1] - yzx[k]) * (zxy[k - 1] + zxy[k])
        normal[these] = total
    normal = _unit(normal.astype(float))
    normal[~normal.any(axis=1), 2] = 1.0  # a face of no area: Blender gives it +Z
    return normal


def _vertex_normals(faces, verts):
    """(len(verts), 3) smooth normals of vertices `verts` as Blender's normals_calc_verts works them
    out, from the faces (triangles and quads) around them alone: each face's normal weighted by its
    angle at the vertex."""
    pos, corners, starts = faces[:3]
    around = np.zeros(len(pos) // 3, dtype=bool)
    around[verts] = True
    at = np.flatnonzero(around.take(corners))  # the corners at these vertices, and their faces
    touching = np.zeros(len(starts), dtype=bool)
    touching[at // faces.size if faces.size else np.searchsorted(starts, at, side="right") - 1] = True
    which = np.flatnonzero(touching)
    sizes = faces.sizes(which)
    face = np.repeat(np.arange(len(which)), sizes)
    first, size = starts[which][face], sizes[face]
    offset = np.arange(len(face)) - np.repeat(np.cumsum(sizes) - sizes, sizes)  # each corner's place
    here = corners[first + offset]
    p = pos.reshape(-1, 3)
    edge = p.take(corners[first + (offset + 1) % size], axis=0) - p.take(here, axis=0)  # from each corner to the next
    edge = _unit(edge)
    wanted = np.flatnonzero(around[here])  # the corners at these vertices: the others only shape faces
    before = wanted + ((offset - 1) % size - offset)[wanted]  # their previous corners, here
    angle = _acos_approx(-_dot(edge[before], edge[wanted]))
    normal = _face_normals(faces, which)[face[wanted]]
    summed = [np.bincount(here[wanted], normal[:, k] * angle, len(around))[verts] for k in range(3)]
    return np.column_stack(summed)


def _unit(v):
    """Rows of `v` scaled to unit length; a row of no length (squared under 1e-35) zero, as Blender's
    math::normalize makes it."""
    squared = _dot(v, v)
    return v * np.where(squared > 1e-35, 1.0 / np.sqrt(np.maximum(squared, 1e-35)), 0.0)[:, None]


def _dot(a, b):
    """Row-wise dot products, summed in the same order whatever the rows (einsum's SIMD sums are not)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _acos_approx(x):
    """Blender's safe_acos_approx (within 5e-5 of arccos), which weighs a vertex normal's faces."""
    f = np.minimum(np.abs(x), 1.0)
    a = np.sqrt(1.0 - f) * (1.5707963267 + f * (-0.213300989 + f * (0.077980478 + f * -0.02164095)))
    return np.where(x < 0, np.pi - a, a)


def _bulk(me, attribute, fallback, out):
    """`out` filled from the mesh attribute (name, data type, domain, property) where the mesh has it
    so, else from the (collection, property) fallback."""
    name, data_type, domain, prop = attribute
    found = me.attributes.get(name)
    if found is not None and found.data_type == data_type and found.domain == domain:
        found.data.foreach_get(prop, out)
    else:
        fallback[0].foreach_get(fallback[1], out)
    return out


def route(ob, depsgraph, warnings):
    """The path's first spline as a world-space polyline, projected to XY."""
    check_object(ob, "CURVE", "path")
    if not ob.data.splines:
        raise WalkerError(f"path '{ob.name}' has no splines; draw a curve")
    spline = ob.data.splines[0]
    if len(ob.data.splines) > 1:
        warnings.append(
            f"path '{ob.name}' has {len(ob.data.splines)} splines; the walker follows the first "
            f"and ignores the other {len(ob.data.splines) - 1}"
        )
    if spline.type == "BEZIER":
        pts = _bezier_points(spline)
    elif spline.type == "POLY":
        pts = [p.co.xyz for p in spline.points] + ([spline.points[0].co.xyz] if spline.use_cyclic_u else [])
    else:
        pts = _tessellated_points(ob, depsgraph)
    if not isinstance(pts, np.ndarray):
        pts = np.array([c for p in pts for c in p], dtype=float).reshape(-1, 3)
    m = np.array(ob.matrix_world)
    return Route(pts @ m[:3, :3].T + m[:3, 3], ob.name, smooth=spline.type != "POLY", closed=spline.use_cyclic_u)


def _bezier_points(spline):
    """(n, 3) points along a Bezier spline, BEZIER_RESOLUTION a segment, in the curve's own space.

    The points of the last spline read are kept: a spline with the very same control points gives
    them again without tessellating it anew (a long path is most of a short bake's reading).
    """
    n = len(spline.bezier_points)
    key = [spline.use_cyclic_u]
    for prop in ("co", "handle_left", "handle_right"):
        a = np.empty(3 * n, dtype=np.float32)
        spline.bezier_points.foreach_get(prop, a)
        key.append(a)
    cached = _BEZIER.get("last")
    if (
        cached is not None
        and cached[0][0] == key[0]
        and all(np.array_equal(a, b) for a, b in zip(cached[0][1:], key[1:]))
    ):
        return cached[1].copy()
    bp = list(spline.bezier_points)
    pairs = list(zip(bp[:-1], bp[1:])) + ([(bp[-1], bp[0])] if spline.use_cyclic_u else [])
    pts = [bp[0].co.copy()] if bp else []
    for a, b in pairs:
        pts += geometry.interpolate_bezier(a.co, a.handle_right, b.handle_left, b.co, BEZIER_RESOLUTION + 1)[1:]
    pts = np.array([c for p in pts for c in p], dtype=float).reshape(-1, 3)
    _BEZIER["last"] = (key, pts)
    return pts.copy()


_BEZIER = {}  # the last Bezier spline read: (its cyclic flag and control points, its points)


def _tessellated_points(ob, depsgraph):
    """NURBS: Blender's own tessellation of a temporary copy at a fine resolution, centre line only."""
    data = ob.data.copy()
    tmp = bpy.data.objects.new("walker_tmp_path", data)
    try:
        while len(data.splines) > 1:
            data.splines.remove(data.splines[-1])
        data.resolution_u = BEZIER_RESOLUTION
        data.bevel_depth = data.extrude = 0.0
        data.bevel_mode = "ROUND"
        data.bevel_object = None
        depsgraph.scene.collection.objects.link(tmp)
        depsgraph.update()
        ev = tmp.evaluated_get(depsgraph)
        me = ev.to_mesh()
        pts = [v.co.copy() for v in me.vertices]
        ev.to_mesh_clear()
    finally:
        bpy.data.objects.remove(tmp)
        bpy.data.curves.remove(data)
    return pts


def evaluated_points(ob, points, frames):
    """(len(frames), len(points), 3) world positions of (bone, "head" | "tail" | (x, y, z) offset) points
    as Blender itself evaluates the scene on each frame; the scene is put back on its current frame
    afterwards."""
    scene = bpy.context.scene
    current = scene.frame_current, scene.frame_subframe
    out = np.empty((len(frames), len(points), 3))
    try:
        for i, f in enumerate(frames):
            scene.frame_set(int(f))
            m = ob.matrix_world
            for j, (bone, end) in enumerate(points):
                pb = ob.pose.bones[bone]
                out[i, j] = m @ _posed_point(pb, end)
    finally:
        scene.frame_set(current[0], subframe=current[1])
    return out


def _posed_point(pb, end):
    """A pose bone's head, tail or point at an offset along its axes, in armature space."""
    if end == "head":
        return pb.head
    if end == "tail":
        return pb.tail
    return pb.matrix @ Vector(end)


STILL = 1e-6  # metres: a terrain whose evaluated vertices move less than this between frames is still
MOTION_SAMPLES = 5  # frames spread over the bake on which the terrain is evaluated and compared


def check_still_terrain(ob, frames):
    """Refuse a terrain whose evaluated world geometry changes over the bake's `frames`: Walker casts
    against the terrain of one frame. What could move it (animation, drivers, constraints, a parent's,
    time-dependent modifiers) names the cause; evaluating the terrain on a few frames spread over the
    bake, and on its keys' frames, tells whether it does (a keyed constant passes, a Scene Time node does
    not)."""
    causes = _motion_causes(ob)
    if not causes:
        return
    keys = _keys(ob)
    checked = (ob.session_uid, tuple(causes), keys.tobytes(), _settings(ob), float(frames[0]), float(frames[-1]))
    if HANDLING:  # playing frames inside Blender's own frame change crashes it: the last check's verdict
        if checked in _STILL:
            return
        raise WalkerError(
            f"terrain '{ob.name}' may move over the bake ({causes[0]}), and Walker can only check that "
            f"between frame changes: turn Live Preview off and on again"
        )
    scene = bpy.context.scene
    current = scene.frame_current, scene.frame_subframe
    keys = keys[(keys[:, 0] >= frames[0]) & (keys[:, 0] <= frames[-1]), 0]
    spread = np.linspace(frames[0], frames[-1], MOTION_SAMPLES)
    check = np.unique(np.r_[current[0], spread, keys].round()).astype(int)
    try:
        shapes = [_world_positions(ob, scene, f) for f in check]
    finally:
        scene.frame_set(current[0], subframe=current[1])
    moves = [len(s) != len(shapes[0]) or np.abs(s - shapes[0]).max() > STILL for s in shapes[1:]]
    if any(moves):
        raise WalkerError(
            f"terrain '{ob.name}' moves over the bake ({causes[0]}); Walker casts against the terrain of "
            f"one frame: bake its animation out or apply it"
        )
    if len(_STILL) > 64:
        _STILL.clear()
    _STILL[checked] = True


_STILL = {}  # the terrains found still, with what could move them as it was then: for frame-change handlers


def _settings(ob):
    """The settings of the terrain's modifiers and the expressions of the drivers of it and its mesh,
    as text: what changes how the causes that check_still_terrain names move it, besides their keys."""
    said = [
        (m.name, [(p.identifier, str(getattr(m, p.identifier, None))) for p in m.bl_rna.properties])
        for m in ob.modifiers
    ]
    for block in (ob, ob.data):
        ad = block.animation_data
        said += [(d.data_path, d.driver.expression) for d in (ad.drivers if ad else ())]
    return repr(said)


def _world_positions(ob, scene, frame):
    """(n, 3) world positions of the terrain's evaluated vertices on `frame`."""
    scene.frame_set(int(frame))
    ob_eval = ob.evaluated_get(depsgraph())
    me = ob_eval.to_mesh()
    try:
        pos = np.empty(len(me.vertices) * 3, dtype=np.float32)
        me.vertices.foreach_get("co", pos)
    finally:
        ob_eval.to_mesh_clear()
    m = np.array(ob_eval.matrix_world)
    return pos.astype(float).reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]


def _motion_causes(ob):
    """What could change the terrain's evaluated world geometry from frame to frame, in words."""
    causes = []
    owner = ob
    while owner is not None:
        whose = "its" if owner is ob else f"its parent '{owner.name}' moves: its"
        causes += [f"{whose} {what}" for what in _animated(owner)]
        causes += [f"{whose} constraint '{c.name}' ({_CONSTRAINT_TYPES[c.type]})" for c in live_constraints(owner)]
        owner = owner.parent
    causes += [f"its mesh's {what}" for what in _animated(ob.data)]
    if ob.data.shape_keys is not None:
        causes += [f"its shape keys' {what}" for what in _animated(ob.data.shape_keys)]
    for mod in ob.modifiers:
        if mod.show_viewport and _time_dependent(mod):
            causes.append(f"its modifier '{mod.name}' changes with time")
        elif mod.show_viewport:  # a Hook, Armature, Lattice, ... deforms it as its object moves
            causes += [f"its modifier '{mod.name}' follows '{target.name}'" for target in _followed(mod)]
    return causes


def _keys(ob):
    """(N, 2) the frames and values of the keys of the terrain's Actions (its own, its parents', its
    mesh's and shape keys'): their frames are where keyed motion turns, which spread frames alone could
    step over (a bump keyed up and down between two of them)."""
    blocks = [ob.data, ob.data.shape_keys]
    owner = ob
    while owner is not None:
        blocks.append(owner)
        owner = owner.parent
    frames = []
    for block in blocks:
        ad = block.animation_data if block is not None else None
        bag = actions.channelbag(ad.action, ad.action_slot) if ad and ad.action and ad.action_slot else None
        for fc in bag.fcurves if bag else ():
            co = np.empty(2 * len(fc.keyframe_points))
            fc.keyframe_points.foreach_get("co", co)
            frames.append(co.reshape(-1, 2))
    return np.concatenate(frames) if frames else np.empty((0, 2))


def _followed(mod):
    """The objects a modifier reads (a Hook's, an Armature's, a Boolean's ...): if one moves, so may the
    terrain, which evaluating it on the bake's frames tells."""
    pointers = [p.identifier for p in mod.bl_rna.properties if p.type == "POINTER" and p.fixed_type == _OBJECT]
    return [ob for ob in (getattr(mod, name) for name in pointers) if ob is not None]


_OBJECT = bpy.types.Object.bl_rna


def _animated(id_block):
    """'location is animated', 'modifiers["Wave"].height is driven': the properties of an ID block its
    Action, NLA strips or drivers change."""
    ad = id_block.animation_data
    if ad is None:
        return []
    found = [f"{d.data_path} is driven" for d in ad.drivers if not d.mute]
    bag = actions.channelbag(ad.action, ad.action_slot) if ad.action and ad.action_slot else None
    found += [f"{fc.data_path} is animated" for fc in (bag.fcurves if bag else ()) if not fc.mute]
    found += [f"NLA track '{t.name}' animates it" for t in ad.nla_tracks if not t.mute and t.strips]
    return list(dict.fromkeys(found))


_TIME_MODIFIERS = {"WAVE", "OCEAN", "BUILD", "EXPLODE", "DYNAMIC_PAINT", "CLOTH", "SOFT_BODY", "FLUID"}


def _time_dependent(mod):
    """A modifier that changes with the frame by itself: a simulation, a wave, a Scene Time node."""
    if mod.type in _TIME_MODIFIERS:
        return True
    return mod.type == "NODES" and mod.node_group is not None and _uses_time(mod.node_group, set())


def _uses_time(tree, seen):
    """Whether a node tree, or a group inside it, reads the scene's time or simulates."""
    seen.add(tree.name)
    if tree.animation_data is not None and _animated(tree):
        return True
    for node in tree.nodes:
        if node.bl_idname in {"GeometryNodeInputSceneTime", "GeometryNodeSimulationInput"}:
            return True
        inner = getattr(node, "node_tree", None)
        if inner is not None and inner.name not in seen and _uses_time(inner, seen):
            return True
    return False
