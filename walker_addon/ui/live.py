"""Live preview (`Object.walker.live`): while a rig is live, Walker's frame-change handler poses it on
every frame as its bake would (pipeline/live.py), and its depsgraph handler marks its plan stale when
an object or Action the rig uses is edited; the next frame change plans again. Bad input turns live off
for that rig with the reason on it (`Object.walker.live_error`): nothing is raised inside a handler.

While live, the rig's own Action plays through no slot (hold_slot). The frame-change, depsgraph and
save handlers (a live rig is saved in its own pose, with its slot) are in Blender's lists only while
some rig is live; the load, undo and redo handlers, always there, hold the live rigs' slots and re-arm
them for the file as it is then."""

import contextlib
import traceback

import bpy
from bpy.app.handlers import persistent

from ..blender import read
from ..blender.write import own_state, put_state
from ..core.errors import WalkerError
from ..pipeline import live
from ..pipeline.bake import baking

_previews = {}  # armature session_uid -> its live.Preview
_own = {}  # armature session_uid -> its own transform and pose from before live went on, put back after
_busy = []  # non-empty while Walker poses or plans: frame_set inside a plan re-enters the handlers
_early = set()  # session_uid of the rigs on_frame_pre posed for the frame being evaluated
_framed = []  # the live rigs on_frame_pre found for that frame, which on_frame_change takes over


def live_rigs(scene):
    return [ob for ob in scene.objects if ob.type == "ARMATURE" and ob.walker.live]


def _all_live():
    """The live rigs of the file, in any scene or none."""
    return [ob for ob in bpy.data.objects if ob.type == "ARMATURE" and ob.walker.live]


def changed(ob):
    """`Object.walker.live` set on or off (its update callback)."""
    uid = ob.session_uid
    _previews.pop(uid, None)
    if not ob.walker.live:
        _own_back(ob, _own.pop(uid, None))
        if not _all_live():
            _disarm()
        return
    ob.walker.live_error = ""
    if ob.pose is None:  # a rig Blender has not evaluated yet (a new object): evaluating it builds its pose
        read.depsgraph()
    if uid not in _own:  # set on again while on: its own pose is still the one from before, not the preview's
        _own[uid] = own_state(ob)
    hold_slot(ob)
    _arm()
    scene = bpy.context.scene
    if scene is not None and scene.objects.get(ob.name) == ob:
        _guarded(_pose, scene, [ob])  # shown at once, not only at the next frame change


@persistent
def on_frame_pre(scene, depsgraph):
    """Before Blender evaluates the frame, each live rig that plays no animation of its own posed from
    the plan it has, so that the frame's one evaluation poses it: a pose written after it
    (on_frame_change) makes Blender copy the rig and evaluate it a second time. An Action assigned to
    the rig since has its slot held first (hold_slot). A rig playing NLA tracks of its own waits for
    on_frame_change: they would overwrite a pose written now. A plan is never made here: making one
    plays frames."""
    _early.clear()
    _framed[:] = [] if _busy else live_rigs(scene)
    frame = scene.frame_current + scene.frame_subframe
    for ob in _framed:
        if baking(ob):  # the bake plays its own Action to check it
            continue
        hold_slot(ob)
        preview = _previews.get(ob.session_uid)
        if preview is None or plays_own(ob):
            continue
        try:
            if live.kept(preview, live.inputs(ob, scene)):
                preview.show(ob, frame)
                _early.add(ob.session_uid)
        except Exception as exc:  # never out of a handler: the rig's live preview goes off, saying why
            _stop(ob, exc)


@persistent
def on_frame_change(scene, depsgraph):
    if not _busy:  # an edit without view_layer.update() shows only here, among what the frame's drivers update
        _note([u for u in depsgraph.updates if u.is_updated_geometry or u.is_updated_transform or u.is_updated_shading])
        rigs = [ob for ob in _framed or live_rigs(scene) if ob.walker.live and not _posed_early(ob)]
        _early.clear()
        _framed.clear()
        if not rigs:
            return
        read.HANDLING.append(depsgraph)
        try:
            _guarded(_pose, scene, rigs)
        finally:
            read.HANDLING.pop()


def plays_own(ob):
    """Whether the rig's own animation (an Action through a slot, or an NLA track) plays on it as Blender
    changes frame."""
    ad = ob.animation_data
    return ad is not None and ((ad.action is not None and ad.action_slot is not None) or len(ad.nla_tracks) > 0)


def hold_slot(ob):
    """While live, the rig's own Action stays assigned (with its users) but plays through no slot, its
    slot's identifier kept in `Object.walker.live_slot`, saved with the file: the preview's pose then
    needs no second evaluation of the rig after the Action's (from a copy of the rig), and the bones the
    preview leaves hold their own pose, as under its bake. NLA tracks (muted ones: a plan refuses
    tracks that play) keep their slot; the preview's pose is then written after the evaluation. A rig
    Blender has not evaluated yet has no pose, and unassigning its slot then crashes Blender (4.5 and
    5.0): it is held on a frame change after."""
    ad = ob.animation_data
    if ad is None or ad.action_slot is None or ad.action is None or len(ad.nla_tracks) or ob.pose is None:
        return
    ob.walker.live_slot = ad.action_slot.identifier
    ad.action_slot = None


def give_slot_back(ob):
    """The slot hold_slot set aside, given back to the Action the rig has, if it has that slot and
    plays through none."""
    held, ob.walker.live_slot = ob.walker.live_slot, ""
    ad = ob.animation_data
    if held and ad is not None and ad.action is not None and ad.action_slot is None:
        slot = ad.action.slots.get(held)
        if slot is not None:
            ad.action_slot = slot


def _own_back(ob, own):
    """The rig given back its own Action slot and its own state `own` (from before live), as live goes
    off, before a save and as Walker is disabled."""
    give_slot_back(ob)
    put_state(ob, own)


def _posed_early(ob):
    """Whether on_frame_pre posed the rig for this frame from a plan that nothing made stale since."""
    preview = _previews.get(ob.session_uid)
    return ob.session_uid in _early and preview is not None and not preview.stale


@persistent
def on_depsgraph_update(scene, depsgraph):
    if not _busy:
        edited = _note(depsgraph.updates)
        for ob in live_rigs(scene):
            preview = _previews.get(ob.session_uid)
            if preview is None:
                continue
            if ob.session_uid in edited and ob.session_uid in _own:  # a pose given to bones Walker does not key
                live.keep_own(preview, ob, _own[ob.session_uid])
            if not preview.stale and live.walk_keys(ob) != preview.walk_keys:
                preview.stale = True


@persistent
def on_file_change(*args):
    """After a file is opened, or undo or redo, the handlers armed for the rigs live in it, their slots
    held, planned anew (the plans held the objects as they were)."""
    _previews.clear()
    _framed.clear()
    rigs = _all_live()
    for ob in rigs:  # a step undone or redone may have a slot assigned (Bake Walk's own)
        hold_slot(ob)
    if rigs:
        _arm()
    else:
        _disarm()


@persistent
def on_load(*args):
    """A live rig of the file opened was saved in its own pose (on_save): kept as its own."""
    _own.clear()  # a rig's own pose from before went with its file
    for ob in _all_live():
        _own[ob.session_uid] = own_state(ob)
    on_file_change()


@persistent
def on_save(*args):
    """Before a save, each live rig given its own pose, place and Action slot back, so that the file (and
    the command line's bake of it, or its next opening) holds the rig's own animation, not the preview's."""
    for ob in _all_live():
        _own_back(ob, _own.get(ob.session_uid))


@persistent
def on_saved(*args):
    """After a save, the live rigs' slots held and the rigs posed again."""
    for ob in _all_live():
        hold_slot(ob)
    scene = bpy.context.scene
    if scene is not None and not _busy:
        _guarded(_pose, scene, live_rigs(scene))


def _note(updates):
    """Mark stale each plan that watches an ID the depsgraph updated; the session_uid of those IDs."""
    ids = {u.id.original.session_uid for u in updates}
    for preview in _previews.values():
        if preview.watched & ids:
            preview.stale = True
    return ids


def _pose(scene, rigs):
    frame = scene.frame_current + scene.frame_subframe
    for ob in rigs:
        if baking(ob):  # the bake plays its own Action to check it
            continue
        try:
            preview = _previews[ob.session_uid] = live.plan(ob, scene, _previews.get(ob.session_uid), own_pose)
            preview.show(ob, frame)
        except Exception as exc:  # never out of a handler: the rig's live preview goes off, saying why
            _stop(ob, exc)


def _guarded(pose, scene, rigs):
    _busy.append(True)
    try:
        pose(scene, rigs)
    finally:
        _busy.pop()


def _stop(ob, exc):
    if isinstance(exc, WalkerError):
        reason = str(exc)
    else:  # a fault of Walker's own: its traceback for the report
        traceback.print_exc()
        reason = f"{type(exc).__name__}: {exc}"
    ob.walker.live_error = reason
    ob.walker.live = False  # its update callback gives the rig its own pose back
    print(f"walker: live preview of armature '{ob.name}' is off: {reason}")


@contextlib.contextmanager
def own_pose(ob):
    """`ob` in its own transform and pose from before live went on, for what reads the rig (a plan made
    anew, a bake): the preview's pose is not its own. The next frame change poses it again. Yields that
    own_state, whose pose a plan shows for the bones Walker does not key (one copy: keep_own edits it)."""
    uid = ob.session_uid
    put_state(ob, _own.get(uid))
    if uid in _own and _own[uid][2] != [b.name for b in ob.pose.bones]:  # bones added or removed since
        _own[uid] = own_state(ob)
    yield _own.get(uid)


_ARMED = (
    ("frame_change_pre", on_frame_pre),
    ("frame_change_post", on_frame_change),
    ("depsgraph_update_post", on_depsgraph_update),
    ("save_pre", on_save),
    ("save_post", on_saved),
)
_ALWAYS = (("load_post", on_load), ("undo_post", on_file_change), ("redo_post", on_file_change))


def _arm():
    for name, handler in _ARMED:
        handlers = getattr(bpy.app.handlers, name)
        if handler not in handlers:
            handlers.append(handler)


def _disarm(armed=_ARMED):
    for name, handler in armed:
        handlers = getattr(bpy.app.handlers, name)
        if handler in handlers:
            handlers.remove(handler)


def register():
    for name, handler in _ALWAYS:
        getattr(bpy.app.handlers, name).append(handler)


def unregister():
    _disarm(_ARMED + _ALWAYS)
    for ob in _all_live():  # Walker disabled: its live rigs play their own animation again
        _own_back(ob, _own.get(ob.session_uid))
    _previews.clear()
    _own.clear()
    _early.clear()
    _framed.clear()
