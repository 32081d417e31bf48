"""Walker's operators: thin shells over bake() and the demo, each undoable and reporting errors."""

import bpy

from ..blender import actions, read, retarget
from ..core.errors import WalkerError
from ..core.grounding import CONTACT_ROLES
from ..core.names import guess_walks, match_rig, resolve_contacts
from ..core.pose import ROLES
from ..pipeline.bake import analyze
from ..pipeline.cycle import make_cycle
from ..pipeline.history import bake_recorded, bake_settings, fill, missing
from ..pipeline.job import walk_contacts
from .context import active_armature, reports_errors
from .live import own_pose


def _poll_armature(cls, context):
    if active_armature(context) is None:
        cls.poll_message_set("Make an armature the active object")
        return False
    return True


class WALKER_OT_bake(bpy.types.Operator):
    """Bake the active armature walking along its path over its terrain into a new Action"""

    bl_idname = "walker.bake"
    bl_label = "Bake Walk"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        gaps = missing(context.active_object)
        if gaps:
            cls.poll_message_set("Walker needs " + ", ".join(gaps))
            return False
        return True

    @reports_errors
    def execute(self, context):
        ob, wm = context.active_object, context.window_manager
        st = ob.walker
        workspace = context.workspace

        def progress(fraction, text):
            wm.progress_update(int(100 * fraction))
            if workspace is not None:
                workspace.status_text_set(f"Walker: {text}")

        wm.progress_begin(0, 100)
        try:
            with own_pose(ob):  # while live, the bake reads the rig's own pose, not the preview's
                result = bake_recorded(ob, st.terrain, st.path, st.walks(), bake_settings(st), context.scene, progress)
        finally:
            wm.progress_end()
            if workspace is not None:
                workspace.status_text_set(None)
        s = result.report["summary"]
        for w in result.warnings:
            self.report({"WARNING"}, w)
        for note in result.notes + result.ground_notes:
            self.report({"INFO"}, note)
        self.report(
            {"INFO"},
            f"Baked '{s['action']}': {s['frames']} frames, θ {s['theta_range_deg']}°, "
            f"φ {s['phi_range_deg']}°, ground error ≤ {s['worst_ground_error_mm']} mm, "
            f"{s['bake_seconds']} s",
        )
        return {"FINISHED"}


class WALKER_OT_clear_bake(bpy.types.Operator):
    """Remove the baked Action and give the armature back the Action it had before"""

    bl_idname = "walker.clear_bake"
    bl_label = "Clear Bake"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not _poll_armature(cls, context):
            return False
        if context.active_object.walker.baked_action is None:
            cls.poll_message_set("This armature has no Walker bake to clear")
            return False
        return True

    def execute(self, context):
        ob = context.active_object
        st = ob.walker
        baked, previous = st.baked_action, st.previous_action
        if ob.animation_data and ob.animation_data.action == baked:
            if previous is not None:
                actions.assign(ob, previous, actions.object_slot(previous, ob) or previous.slots[0])
            else:
                ob.animation_data.action = None
        name = baked.name
        bpy.data.actions.remove(baked)
        st.previous_action = None
        st.last_summary = ""
        self.report({"INFO"}, f"Removed '{name}'" + (f"; '{previous.name}' is assigned again" if previous else ""))
        return {"FINISHED"}


class WALKER_OT_add_demo(bpy.types.Operator):
    """Add the demo rig with its five walks, a hilly terrain and an S-shaped path, ready to bake"""

    bl_idname = "walker.add_demo"
    bl_label = "Add Walker Demo"
    bl_options = {"REGISTER", "UNDO"}

    rig: bpy.props.EnumProperty(
        name="Rig",
        items=[
            ("walker", "Walker Demo Rig", "The demo rig the five walks were made on"),
            ("rigify-metarig", "Rigify Metarig", "Rigify's human metarig, with the five walks retargeted"),
            (
                "rigify",
                "Rigify Rig",
                "The rig Rigify generates from its metarig (a few seconds), the walks on its controls, legs in IK",
            ),
        ],
        default="walker",
        description="The armature the demo walks on",
    )

    @classmethod
    def poll(cls, context):
        if context.scene is None:
            cls.poll_message_set("There is no scene to add the demo to")
            return False
        if context.mode != "OBJECT":
            cls.poll_message_set("Switch to Object Mode first")
            return False
        return True

    def execute(self, context):
        built = retarget.build_demo(context.scene, self.rig)
        ob = built["armature"]
        fill(ob, built["walks"], built["terrain"], built["path"])
        st = ob.walker
        self.report(
            {"INFO"}, f"Added the Walker demo: armature '{ob.name}', terrain '{st.terrain.name}', path '{st.path.name}'"
        )
        return {"FINISHED"}


class WALKER_OT_assign_walks(bpy.types.Operator):
    """Fill the empty base-walk slots from this rig's Actions by their names (flat, uphill, downhill, ...)"""

    bl_idname = "walker.assign_walks"
    bl_label = "Assign Walks by Name"
    bl_options = {"REGISTER", "UNDO"}

    overwrite: bpy.props.BoolProperty(name="Overwrite", description="Also replace slots already filled")

    poll = classmethod(_poll_armature)

    @reports_errors
    def execute(self, context):
        ob = context.active_object
        st = ob.walker
        own = [a.name for a in bpy.data.actions if read.keys_rig(a, ob)]
        found = guess_walks(own)
        filled = []
        for role in ROLES:
            if role in found and (self.overwrite or getattr(st, role) is None):
                setattr(st, role, bpy.data.actions[found[role]])
                filled.append(f"{role}: {found[role]}")
        if not filled:
            raise WalkerError(
                f"No Action of armature '{ob.name}' matched an empty slot by name "
                f"(flat, uphill, downhill, left_high, right_high); pick them by hand"
            )
        self.report({"INFO"}, "Assigned " + ", ".join(filled))
        return {"FINISHED"}


class WALKER_OT_detect_contacts(bpy.types.Operator):
    """Fill in the heel and toe points from the bone names, or the legs and flat walk; Sole points if no heel bone"""

    bl_idname = "walker.detect_contacts"
    bl_label = "Detect Heel and Toe"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(_poll_armature)

    @reports_errors
    def execute(self, context):
        ob = context.active_object
        bone_names = [b.name for b in ob.data.bones]
        if match_rig(bone_names) is None and ob.walker.flat is not None:
            found, points = walk_contacts(ob, ob.walker.flat, ob.walker.forward_axis)
            said = f"Heel and toe points on the legs {found}"
        else:
            preset, points = resolve_contacts(bone_names)
            said = f"Heel and toe points from the {preset} bone names"
        for role in CONTACT_ROLES:
            point = getattr(ob.walker, role)
            point.bone, point.end = points[role]
        self.report({"INFO"}, said)
        return {"FINISHED"}


class WALKER_OT_analyze_course(bpy.types.Operator):
    """Sample the slopes along the path without baking: θ and φ ranges, steep stretches, gaps"""

    bl_idname = "walker.analyze_course"
    bl_label = "Analyze Course"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        if not _poll_armature(cls, context):
            return False
        gaps = [n for n in ("terrain", "path") if getattr(context.active_object.walker, n) is None]
        if gaps:
            cls.poll_message_set("Walker needs " + " and ".join(gaps))
            return False
        return True

    @reports_errors
    def execute(self, context):
        st = context.active_object.walker
        survey = analyze(st.terrain, st.path)
        for line in survey["lines"]:
            self.report({"WARNING"} if line.startswith(("Steeper", "Off")) else {"INFO"}, line)
        return {"FINISHED"}


class WALKER_OT_make_cycle(bpy.types.Operator):
    """Cut one walk cycle out of a take of the active armature into a new cyclic Action, ready as a base walk"""

    bl_idname = "walker.make_cycle"
    bl_label = "Make Walk Cycle"
    bl_options = {"REGISTER", "UNDO"}

    take: bpy.props.StringProperty(name="Take", description="The Action of a long take of this armature")
    cycle_name: bpy.props.StringProperty(
        name="Name", description="Name of the new walk cycle Action (empty: the take's name with _cycle)"
    )
    use_frames: bpy.props.BoolProperty(
        name="Given Frames", description="Cut the frames given, instead of finding a steady, straight stretch"
    )
    frame_start: bpy.props.IntProperty(name="Start", description="The cycle's first frame", default=1)
    frame_end: bpy.props.IntProperty(name="End", description="The cycle's last frame, the first again", default=26)
    replace: bpy.props.BoolProperty(name="Replace", description="Replace an existing Action of that name")

    poll = classmethod(_poll_armature)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        layout = self.layout
        layout.prop_search(self, "take", bpy.data, "actions")
        layout.prop(self, "cycle_name")
        layout.prop(self, "use_frames")
        row = layout.row(align=True)
        row.active = self.use_frames
        row.prop(self, "frame_start")
        row.prop(self, "frame_end")
        layout.prop(self, "replace")

    @reports_errors
    def execute(self, context):
        ob = context.active_object
        take = bpy.data.actions.get(self.take)
        if take is None:
            raise WalkerError(f"no Action named '{self.take}' in the file; pick the take to cut the cycle from")
        frames = (self.frame_start, self.frame_end) if self.use_frames else None
        st = ob.walker
        cycle = make_cycle(
            ob, take, self.cycle_name or None, frames, st.forward_axis, st.contacts(), self.replace, context.scene
        )
        self.report(
            {"INFO"},
            f"Made walk cycle '{cycle.action.name}': frames {cycle.frames[0]}-{cycle.frames[1]} "
            f"({cycle.length} frames), {cycle.speed:.2f} m/s, seam's largest jump {cycle.seam_jump * 1000:.1f} mm",
        )
        return {"FINISHED"}


classes = (
    WALKER_OT_bake,
    WALKER_OT_clear_bake,
    WALKER_OT_add_demo,
    WALKER_OT_assign_walks,
    WALKER_OT_detect_contacts,
    WALKER_OT_analyze_course,
    WALKER_OT_make_cycle,
)
register, unregister = bpy.utils.register_classes_factory(classes)
