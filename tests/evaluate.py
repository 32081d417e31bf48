"""Blender's own evaluation of a baked armature, frame by frame (slow on purpose: it is the oracle)."""

import bpy
import numpy as np
from mathutils import Vector

from walker_addon.blender import actions
from walker_addon.core.grounding import CONTACT_ROLES


def contact_points(ob, contacts, frames):
    """(F, 4, 3) world heel/toe points as Blender poses them at each frame; each point "BONE:head",
    "BONE:tail" or "BONE:X/Y/Z" (that offset from the bone's head along its axes)."""
    out = np.empty((len(frames), 4, 3))
    for i, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        for j, role in enumerate(CONTACT_ROLES):
            bone, _, end = contacts[role].rpartition(":")
            pb = ob.pose.bones[bone]
            if end in ("head", "tail"):
                point = getattr(pb, end)
            else:
                point = pb.matrix @ Vector([float(v) for v in end.split("/")])
            out[i, j] = ob.matrix_world @ point
    return out


def ground_height(terrain, xy):
    """Terrain height under world points, from the object's own ray cast in its local space."""
    inv = terrain.matrix_world.inverted()
    dg = bpy.context.evaluated_depsgraph_get()
    out = np.empty(len(xy))
    for k, (x, y) in enumerate(xy):
        origin = inv @ Vector((x, y, 1000.0))
        direction = (inv.to_3x3() @ Vector((0, 0, -1))).normalized()
        hit, loc, _, _ = terrain.evaluated_get(dg).ray_cast(origin, direction)
        assert hit, f"no ground under {(x, y)}"
        out[k] = (terrain.matrix_world @ loc).z
    return out


def gaps(ob, terrain, contacts, frames):
    """(F, 4) height of each contact point above the terrain, as Blender evaluates the bake and the
    terrain on each frame (a terrain that moves is measured where it is on that frame)."""
    out = np.empty((len(frames), 4))
    for i, f in enumerate(frames):
        pts = contact_points(ob, contacts, [f])[0]  # leaves the scene on frame f
        out[i] = pts[:, 2] - ground_height(terrain, pts[:, :2])
    return out


def keys(action, slot=None, props=("co",)):
    """{(data path, array index): the keys' `props`, read in bulk and laid end to end} of the F-curves
    of an Action's slot (its first by default); {} where the slot has no channels."""
    bag = actions.channelbag(action, slot or action.slots[0])
    out = {}
    for fc in bag.fcurves if bag else ():
        arrays = [np.empty(2 * len(fc.keyframe_points)) for _ in props]
        for prop, a in zip(props, arrays):
            fc.keyframe_points.foreach_get(prop, a)
        out[(fc.data_path, fc.array_index)] = np.concatenate(arrays)
    return out


def ground_height_or_nan(terrain, xy):
    """As ground_height, with NaN where the terrain has no ground under a point (a hole, past its edge)."""
    inv = terrain.matrix_world.inverted()
    dg = bpy.context.evaluated_depsgraph_get()
    ev = terrain.evaluated_get(dg)
    direction = (inv.to_3x3() @ Vector((0, 0, -1))).normalized()
    out = np.full(len(xy), np.nan)
    for k, (x, y) in enumerate(xy):
        hit, loc, _, _ = ev.ray_cast(inv @ Vector((x, y, 1000.0)), direction)
        if hit:
            out[k] = (terrain.matrix_world @ loc).z
    return out
