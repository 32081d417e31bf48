"""The "Walker" tab in the 3D View sidebar."""

import bpy

from ..choices import default_action_name
from ..core.grounding import CONTACT_ROLES
from ..core.pose import ROLES
from ..pipeline.history import WALK_LABELS, missing
from .context import active_armature


class _WalkerPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Walker"


class _ArmaturePanel(_WalkerPanel):
    bl_parent_id = "WALKER_PT_main"

    @classmethod
    def poll(cls, context):
        return active_armature(context) is not None


class WALKER_PT_main(_WalkerPanel, bpy.types.Panel):
    bl_label = "Walker"

    def draw(self, context):
        layout = self.layout
        ob = active_armature(context)
        if ob is None:
            layout.label(text="Select an armature to bake", icon="INFO")
            layout.operator("walker.add_demo", icon="ARMATURE_DATA")
            return
        gaps = missing(ob)
        if gaps:
            box = layout.box()
            box.alert = True
            box.label(text="Needs:", icon="ERROR")
            for gap in gaps:
                box.label(text=gap)
        row = layout.row(align=True)
        row.scale_y = 1.4
        row.operator("walker.bake", icon="RENDER_ANIMATION")
        layout.prop(ob.walker, "live", toggle=True, icon="PLAY")
        if ob.walker.live_error:
            box = layout.box()
            box.alert = True
            box.label(text="Live preview stopped:", icon="ERROR")
            box.label(text=ob.walker.live_error)
        layout.operator("walker.add_demo", icon="ARMATURE_DATA")


def _required(layout, st, names):
    """A row for each of these settings, in red while it is empty."""
    for name in names:
        row = layout.row()
        row.alert = getattr(st, name) is None
        row.prop(st, name)


class WALKER_PT_walks(_ArmaturePanel, bpy.types.Panel):
    bl_label = "Base Walks"

    def draw(self, context):
        layout = self.layout
        st, col = active_armature(context).walker, layout.column()
        _required(col, st, ROLES[:1])
        for role in ROLES[1:]:  # a slope walk left out gives its weight to the walk below it
            col.prop(st, role, text=WALK_LABELS[role][0] + (" (left out)" if getattr(st, role) is None else ""))
        layout.operator("walker.assign_walks", icon="AUTO")
        layout.operator("walker.make_cycle", icon="ACTION")


class WALKER_PT_course(_ArmaturePanel, bpy.types.Panel):
    bl_label = "Course"

    def draw(self, context):
        layout = self.layout
        st = active_armature(context).walker
        _required(layout, st, ("terrain", "path"))
        col = layout.column(heading="Frames")
        col.prop(st, "use_scene_start")
        sub = col.row()
        sub.active = not st.use_scene_start
        sub.prop(st, "frame_start")
        col.prop(st, "to_path_end")
        sub = col.row()
        sub.active = not st.to_path_end
        sub.prop(st, "frame_end")
        layout.prop(st, "speed_mode", expand=True)
        if st.speed_mode == "FIXED":
            layout.prop(st, "speed")
        layout.prop(st, "forward_axis")
        layout.prop(st, "holes")
        layout.operator("walker.analyze_course", icon="VIEWZOOM")


class WALKER_PT_feet(_ArmaturePanel, bpy.types.Panel):
    bl_label = "Feet"

    def draw(self, context):
        layout = self.layout
        ob = active_armature(context)
        st = ob.walker
        if st.contacts() is None:
            layout.label(text="Found from bone names at bake time", icon="INFO")
        for role in CONTACT_ROLES:
            point = getattr(st, role)
            row = layout.row(align=True)
            row.prop_search(point, "bone", ob.data, "bones", text=role.replace("_", " ").title())
            row.prop(point, "end", text="")
        layout.operator("walker.detect_contacts", icon="BONE_DATA")
        layout.prop(st, "paper")
        col = layout.column(heading="Beyond the Paper")
        col.active = not st.paper
        for name in ("foot_ik", "foot_lock", "swing_clearance", "foot_align", "smoothing"):
            row = col.row()
            row.active = name not in ("foot_lock", "swing_clearance") or st.foot_ik
            row.prop(st, name)
        sub = col.row()
        sub.active = st.smoothing
        sub.prop(st, "smoothing_window")


class WALKER_PT_output(_ArmaturePanel, bpy.types.Panel):
    bl_label = "Output"

    def draw(self, context):
        layout = self.layout
        ob = active_armature(context)
        st = ob.walker
        layout.prop(st, "action_name", placeholder=default_action_name(ob.name))
        layout.prop(st, "replace")
        layout.prop(st, "root_motion")
        layout.prop(st, "allow_ground_error")
        layout.prop(st, "verify_all")
        row = layout.row(align=True)
        row.operator("walker.bake", icon="RENDER_ANIMATION")
        row.operator("walker.clear_bake", icon="TRASH", text="")
        s = st.summary()
        if s:
            box = layout.box()
            box.label(text=f"Last bake: {s['action']}", icon="ACTION")
            box.label(text=f"Frames {s['frame_range'][0]}-{s['frame_range'][1]} ({s['frames']})")
            box.label(text="θ {:.1f}° to {:.1f}°".format(*s["theta_range_deg"]))
            box.label(text="φ {:.1f}° to {:.1f}°".format(*s["phi_range_deg"]))
            box.label(text=f"Worst ground error {s['worst_ground_error_mm']:.3f} mm")
            q = s.get("quality", {}).get(s.get("mode", "paper"))
            if q:
                box.label(text=f"Penetration {q['penetration_max_mm']:.1f} mm, float {q['stance_float_max_mm']:.1f} mm")
                box.label(text=f"Stance drift {q['stance_drift_max_mm']:.1f} mm, skating {q['skating_ratio']:.0%}")
            box.label(text=f"Baked in {s['bake_seconds']:.2f} s")


classes = (WALKER_PT_main, WALKER_PT_walks, WALKER_PT_course, WALKER_PT_feet, WALKER_PT_output)
register, unregister = bpy.utils.register_classes_factory(classes)
