"""Slotted-Action helpers (Blender 4.5+): channelbags, bulk key writing, assignment."""

import numpy as np
from bpy_extras import anim_utils

_LINEAR = 1  # Keyframe.interpolation enum value of 'LINEAR'


def new_action(name, ob):
    """A new Action with one OBJECT slot named after `ob`; returns (action, slot)."""
    import bpy

    action = bpy.data.actions.new(name)
    slot = action.slots.new(id_type="OBJECT", name=ob.name)
    return action, slot


def object_slot(action, ob):
    """The slot of `action` that animates `ob`: its assigned one, else one named after it, else the
    only one; None when several slots leave it in doubt."""
    ad = ob.animation_data
    if ad and ad.action == action and ad.action_slot:
        return ad.action_slot
    slots = [s for s in action.slots if s.target_id_type in {"OBJECT", "UNSPECIFIED"}]
    for s in slots:
        if s.name_display == ob.name:
            return s
    return slots[0] if len(slots) == 1 else None


def channelbag(action, slot, create=False):
    if create:
        return _ensure_channelbag(action, slot)
    return anim_utils.action_get_channelbag_for_slot(action, slot)


def _ensure_channelbag(action, slot):
    """anim_utils.action_ensure_channelbag_for_slot, which Blender 4.5 lacks: the first layer's first
    keyframe strip (each made if missing), and that strip's channelbag for `slot`."""
    ensure = getattr(anim_utils, "action_ensure_channelbag_for_slot", None)
    if ensure is not None:
        return ensure(action, slot)
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def write_fcurve(bag, data_path, index, frames, values, group=""):
    """One F-curve keyed at every frame, written in bulk with LINEAR interpolation."""
    return CurveWriter(bag).write(data_path, index, frames, values, group)


class CurveWriter:
    """F-curves keyed in bulk into one channelbag, every key LINEAR.

    On Blender 5.0+ a curve with as many keys and the same array index as one already written starts
    as a copy of it (`fcurves.new_from_fcurve`), its keys already LINEAR, so only their values are set:
    setting a million keys' interpolation one by one costs more than copying them. Keys in strictly
    increasing frames are written as Blender's own bake (`bpy_extras.anim_utils`) writes them: without
    `fc.update()`, which would only sort and de-duplicate keys that need neither and compute Bezier
    handles that a LINEAR key never reads (evaluation, drawing and playback go by the keys alone; an
    edit that makes a key Bezier computes its handles then). Other keys get the whole `fc.update()`.
    The frames array a call is given is kept, with its keys' frames, for the next calls that give the
    very same array (a bake's channels share one): it must not change in between.
    """

    def __init__(self, bag):
        self.bag = bag
        self.copy = getattr(bag.fcurves, "new_from_fcurve", None)
        self.written = {}  # (keys, array index) -> an F-curve written here: the next one's template
        self.frames = None, None, False  # the last frames written, their keys' co, whether they increase
        self.groups = {}  # name -> the channel group: a look-up by name costs more than writing a curve's keys

    def write(self, data_path, index, frames, values, group=""):
        n = len(frames)
        if frames is not self.frames[0]:  # the channels of a bake share one frames array: worked out once
            co = np.empty(2 * n, dtype=np.float32)
            co[0::2] = frames
            self.frames = frames, co, bool((co[2::2] > co[0:-2:2]).all())
        _, co, increasing = self.frames
        co[1::2] = values
        like = self.written.get((n, index)) if self.copy else None
        if like is not None:
            fc = self.copy(like, data_path=data_path)
            if group:
                fc.group = self._group(group)
        else:
            fc = _new_fcurve(self.bag, data_path, index, group)
            fc.keyframe_points.add(n)
            fc.keyframe_points.foreach_set("interpolation", np.full(n, _LINEAR, dtype=np.int32))
        fc.keyframe_points.foreach_set("co", co)
        if increasing:
            fc.id_data.update_tag()  # what fc.update() would tag: the Action's animation changed
            self.written.setdefault((n, index), fc)
        else:
            fc.update()
        return fc

    def _group(self, name):
        if name not in self.groups:
            self.groups[name] = self.bag.groups.get(name) or self.bag.groups.new(name)
        return self.groups[name]


def _new_fcurve(bag, data_path, index, group):
    """bag.fcurves.new with its group; Blender 4.5's new() takes no group_name, so the group is set after."""
    if "group_name" in bag.fcurves.bl_rna.functions["new"].parameters:
        return bag.fcurves.new(data_path, index=index, group_name=group)
    fc = bag.fcurves.new(data_path, index=index)
    if group:
        fc.group = bag.groups.get(group) or bag.groups.new(group)
    return fc


def assign(ob, action, slot):
    """Make `ob` play `action` through `slot`, or through none (a live rig's held Action, ui/live.py)."""
    ad = ob.animation_data or ob.animation_data_create()
    ad.action = action
    # Blender may pick the slot itself on assignment; re-setting the same slot crashes bpy 5.0.1.
    if slot is None:
        if ad.action_slot is not None:
            ad.action_slot = None
    elif ad.action_slot is None or ad.action_slot.handle != slot.handle:
        ad.action_slot = slot
