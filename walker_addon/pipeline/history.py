"""An armature's Walker record, shared by the panel and the command line: which settings its saved
`Object.walker` stands for, what a bake still needs, and the last bake and the Action it replaced."""

import dataclasses
import json

from ..choices import action_name
from ..core.errors import WalkerError
from ..core.names import resolve_contacts
from .bake import bake
from .settings import Settings

WALK_LABELS = {
    "flat": ("Flat", "The walk on level ground"),
    "uphill": ("Uphill", "The walk up a 45° slope"),
    "downhill": ("Downhill", "The walk down a 45° slope"),
    "cross_left_high": ("Across, Left High", "The walk across a 45° slope, ground high on the left"),
    "cross_right_high": ("Across, Right High", "The walk across a 45° slope, ground high on the right"),
}


def missing(ob):
    """What the bake still needs, as short phrases for the panel and poll messages."""
    if ob is None or ob.type != "ARMATURE":
        return ["an active armature"]
    st = ob.walker
    out = ["the flat walk"] if st.flat is None else []  # a slope walk may be left out (see method.md)
    out += [name for name in ("terrain", "path") if getattr(st, name) is None]
    try:
        resolve_contacts([b.name for b in ob.data.bones], st.contacts())
    except WalkerError:
        out.append("heel and toe points")
    return out


def bake_settings(st):
    """The bake Settings an armature's saved Walker settings stand for."""
    return Settings(
        frame_start=None if st.use_scene_start else st.frame_start,
        frame_end=None if st.to_path_end else st.frame_end,
        speed=st.speed if st.speed_mode == "FIXED" else None,
        forward_axis=st.forward_axis,
        contacts=st.contacts(),
        action_name=st.action_name or None,
        replace=st.replace,
        paper=st.paper,
        foot_ik=st.foot_ik,
        foot_align=st.foot_align,
        foot_lock=st.foot_lock,
        swing_clearance=st.swing_clearance,
        smoothing=st.smoothing,
        smoothing_window=st.smoothing_window or None,
        holes=st.holes,
        allow_ground_error=st.allow_ground_error or None,
        verify="all" if st.verify_all else "risky",
        root_motion=st.root_motion,
    )


def fill(ob, walks, terrain, path):
    """Point an armature's Walker settings at its walks, terrain and path, and its heel and toe bones."""
    st = ob.walker
    for role, action in walks.items():
        setattr(st, role, action)
    st.terrain, st.path = terrain, path
    _, points = resolve_contacts([b.name for b in ob.data.bones])
    for role, (bone, end) in points.items():
        getattr(st, role).bone, getattr(st, role).end = bone, end


def bake_recorded(ob, terrain, path, walks, settings, scene=None, progress=None):
    """bake(), keeping the armature's Walker record, the same from the panel and the command line:
    baking again replaces the rig's own last bake, and the bake and the Action it took the place of
    are remembered for Clear Bake and the panel's summary."""
    st = ob.walker
    if st.baked_action is not None and st.baked_action.name == action_name(settings.action_name, ob.name):
        settings = dataclasses.replace(settings, replace=True)
    before = ob.animation_data.action if ob.animation_data else None
    rebake = before is not None and before == st.baked_action  # about to be replaced
    result = bake(ob, terrain, path, walks, settings, scene, progress)
    if before is not None and not rebake:
        st.previous_action = before
    st.baked_action = result.action
    s = result.report["summary"]
    st.last_summary = json.dumps(
        {
            k: s[k]
            for k in (
                "action",
                "frames",
                "frame_range",
                "theta_range_deg",
                "phi_range_deg",
                "worst_ground_error_mm",
                "bake_seconds",
                "mode",
                "quality",
            )
        }
    )
    return result
