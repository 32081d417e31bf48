"""Walker's settings on an armature object (`Object.walker`), saved with the file."""

import json

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from ..blender import read
from ..choices import AXES
from ..core.grounding import CONTACT_ROLES
from ..core.pose import ROLES
from ..pipeline.history import WALK_LABELS
from ..pipeline.settings import Settings
from . import live

FIRST_FRAME, LAST_FRAME = read.playable_frames()
# Every setting can be set on a library override of a linked rig, and its bake record is kept there:
# Blender saves only an override's overridable properties.
OVERRIDE = {"LIBRARY_OVERRIDABLE"}
AXIS_ITEMS = [(a, a, f"The character faces its armature's local {a} axis") for a in AXES]


def _walk_poll(self, action):
    return read.keys_rig(action, self.id_data)


class WalkerPoint(bpy.types.PropertyGroup):
    bone: StringProperty(
        override=OVERRIDE, name="Bone", description="The bone whose head, tail or sole is this contact point"
    )
    end: EnumProperty(
        override=OVERRIDE,
        name="End",
        items=[
            ("head", "Head", "The bone's head"),
            ("tail", "Tail", "The bone's tail"),
            (
                "sole",
                "Sole",
                "On the ground under the bone's head (a heel) or its front (a toe), found from the flat walk's stance",
            ),
        ],
        default="head",
    )


def _walk_pointer(role):
    label, text = WALK_LABELS[role]
    return PointerProperty(
        override=OVERRIDE,
        name=label,
        description=text + " (only Actions that key this rig)",
        type=bpy.types.Action,
        poll=_walk_poll,
    )


class WalkerSettings(bpy.types.PropertyGroup):
    flat: _walk_pointer("flat")
    uphill: _walk_pointer("uphill")
    downhill: _walk_pointer("downhill")
    cross_left_high: _walk_pointer("cross_left_high")
    cross_right_high: _walk_pointer("cross_right_high")

    terrain: PointerProperty(
        override=OVERRIDE,
        name="Terrain",
        type=bpy.types.Object,
        description="The mesh the walker walks on",
        poll=lambda self, ob: ob.type == "MESH",
    )
    path: PointerProperty(
        override=OVERRIDE,
        name="Path",
        type=bpy.types.Object,
        description="The curve the walker follows",
        poll=lambda self, ob: ob.type == "CURVE",
    )
    use_scene_start: BoolProperty(
        override=OVERRIDE, name="Scene Start", default=True, description="Start on the scene's first frame"
    )
    frame_start: IntProperty(
        override=OVERRIDE, name="Start", default=1, min=FIRST_FRAME, max=LAST_FRAME, description="The first baked frame"
    )
    to_path_end: BoolProperty(
        override=OVERRIDE,
        name="Until the End of the Path",
        default=True,
        description="Bake until the walker reaches the end of the path",
    )
    frame_end: IntProperty(
        override=OVERRIDE,
        name="End",
        default=250,
        min=FIRST_FRAME,
        max=LAST_FRAME,
        description="The last baked frame at most",
    )
    speed_mode: EnumProperty(
        override=OVERRIDE,
        name="Speed",
        default="STRIDE",
        items=[
            ("STRIDE", "Stride-Matched", "Advance by the blended stride, so feet in stance do not slide"),
            ("FIXED", "Fixed", "Walk at a fixed speed"),
        ],
    )
    speed: FloatProperty(
        override=OVERRIDE,
        name="Speed",
        default=1.3,
        min=0.01,
        soft_max=5.0,
        unit="VELOCITY",
        description="Walking speed in metres per second; the walks play up to 1.4x faster or 0.7x slower to match it",
    )
    holes: EnumProperty(
        override=OVERRIDE,
        name="Holes",
        default="error",
        items=[
            ("error", "Stop", "Stop with an error naming the frames where the path has no ground under it"),
            ("hold", "Hold Last Ground", "Walk on over holes on the last ground before them, with a warning"),
        ],
        description="What to do where the terrain has no ground under the path",
    )
    forward_axis: EnumProperty(
        override=OVERRIDE,
        name="Forward Axis",
        items=AXIS_ITEMS,
        default="-Y",
        description="The armature's local axis its character faces",
    )

    left_heel: PointerProperty(override=OVERRIDE, type=WalkerPoint, name="Left Heel")
    left_toe: PointerProperty(override=OVERRIDE, type=WalkerPoint, name="Left Toe")
    right_heel: PointerProperty(override=OVERRIDE, type=WalkerPoint, name="Right Heel")
    right_toe: PointerProperty(override=OVERRIDE, type=WalkerPoint, name="Right Toe")
    paper: BoolProperty(
        override=OVERRIDE,
        name="Paper Mode",
        default=False,
        description="The paper's method only: the blend and the body-height correction",
    )
    foot_ik: BoolProperty(
        override=OVERRIDE,
        name="Leg IK",
        default=True,
        description="Plant the feet by two-bone leg IK (stance locking needs it)",
    )
    foot_align: BoolProperty(
        override=OVERRIDE,
        name="Align Feet",
        default=True,
        description="Pitch and roll planted feet to the surface, at most 45°",
    )
    foot_lock: BoolProperty(
        override=OVERRIDE,
        name="Lock Stance",
        default=True,
        description="Keep planted feet fixed in the world for their whole stance",
    )
    swing_clearance: FloatProperty(
        override=OVERRIDE,
        name="Swing Clearance",
        default=Settings.swing_clearance,
        min=0.0,
        soft_max=0.2,
        unit="LENGTH",
        description="How high a swinging foot's sole is kept over the terrain under it, eased in after lift-off "
        "and out before strike (0: as high as the walk swings it; needs the leg IK)",
    )
    smoothing: BoolProperty(
        override=OVERRIDE,
        name="Smooth Slopes",
        default=True,
        description="Take the slopes from the terrain under the whole footprint",
    )
    smoothing_window: FloatProperty(
        override=OVERRIDE,
        name="Window",
        default=0.0,
        min=0.0,
        soft_max=5.0,
        unit="LENGTH",
        description="Footprint length along the path (0: one stride of the flat walk)",
    )

    action_name: StringProperty(
        override=OVERRIDE, name="Action Name", description="Name of the baked Action (empty: <armature>_walk)"
    )
    replace: BoolProperty(
        override=OVERRIDE,
        name="Replace Existing",
        default=False,
        description="Replace an Action of that name; this rig's own last bake is always replaced",
    )
    allow_ground_error: FloatProperty(
        override=OVERRIDE,
        name="Accept Ground Error",
        default=0.0,
        min=0.0,
        soft_max=100.0,
        description="Millimetres of ground error to accept on purpose (0: refuse a planted foot more than 5 mm off "
        "the ground, or Blender playing a contact point more than 2 mm from where Walker put it)",
    )
    root_motion: EnumProperty(
        override=OVERRIDE,
        name="Root Motion",
        default="object",
        items=[
            ("object", "Object", "Key the travel and turning along the path on the armature object"),
            ("bone", "Root Bone", "Key the travel and turning on the top-level bone, where game engines read it"),
        ],
        description="What carries the travel along the path; the world motion is the same",
    )
    verify_all: BoolProperty(
        override=OVERRIDE,
        name="Verify Every Frame",
        default=False,
        description="Check every frame as Blender plays the bake, not only the risky ones and a spread (slower)",
    )
    live: BoolProperty(
        override=OVERRIDE,
        name="Live Preview",
        default=False,
        description="Pose the rig on every frame as Bake Walk would, following edits of its path, terrain, walks "
        "and settings, without writing an Action",
        update=lambda self, context: live.changed(self.id_data),
    )
    live_error: StringProperty(
        override=OVERRIDE, name="Live Preview Error", description="Why live preview last turned itself off"
    )
    live_slot: StringProperty(
        override=OVERRIDE,
        name="Live Preview's Held Slot",
        description="The slot through which the rig plays its own Action, set aside while live and given back after",
    )
    baked_action: PointerProperty(
        override=OVERRIDE, type=bpy.types.Action, name="Baked Action", description="The last bake"
    )
    previous_action: PointerProperty(
        override=OVERRIDE,
        type=bpy.types.Action,
        name="Previous Action",
        description="The Action assigned before the bake, restored by Clear Bake",
    )
    last_summary: StringProperty(override=OVERRIDE, name="Last Bake", description="Summary of the last bake, as JSON")

    def walks(self):
        return {role: getattr(self, role) for role in ROLES}

    def contacts(self):
        """{role: 'BONE:end'} when any point is set, else None (found from bone names at bake time)."""
        points = {r: getattr(self, r) for r in CONTACT_ROLES}
        if not any(p.bone for p in points.values()):
            return None
        return {r: f"{p.bone}:{p.end}" for r, p in points.items() if p.bone}

    def summary(self):
        return json.loads(self.last_summary) if self.last_summary else None


classes = (WalkerPoint, WalkerSettings)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Object.walker = PointerProperty(override=OVERRIDE, type=WalkerSettings, name="Walker")


def unregister():
    del bpy.types.Object.walker
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
