"""The live preview's plan: the bake's own stages up to the Action (`bake.survey`, `bake.place`), each
frame's channels kept as one float32 table, as the Action's keys would hold them, and written into the
rig as Blender changes frame (`Preview.show`)."""

import contextlib
import dataclasses
from dataclasses import dataclass

import numpy as np

from ..blender import actions
from ..blender.write import own_state
from ..core.errors import WalkerError
from ..core.pose import DEFAULTS
from . import output
from .bake import place, survey
from .history import bake_settings, missing
from .job import prepare
from .settings import FEET, Settings

UNSEEN = ("action_name", "replace", "verify")  # settings of the writing alone: the preview does not change
KEEPS_COURSE = (*FEET, "swing_clearance", "allow_ground_error", *UNSEEN)  # read after the course: a change keeps it
_DEFAULT = Settings()
REFRESH = {"OBJECT"}  # enough for the pose too (its geometry, "DATA", costs a quarter more), measured on 4.5-5.3


@dataclass(frozen=True)
class Inputs:
    """What a plan is made from, compared on every frame change: Walker's settings fire no depsgraph
    update when they change."""

    settings: Settings  # the bake's settings
    ids: tuple  # session_uid of each walk (None: left out), the terrain and the path
    scene: tuple  # frame rate, first frame

    def shows_as(self, other):
        """Whether a plan from `other` shows what one from these does: only UNSEEN settings differ."""
        return self._seen(UNSEEN) == other._seen(UNSEEN)

    def keeps_course(self, other):
        """Whether a plan from `other` can keep this one's read and course stages."""
        return self._seen(KEEPS_COURSE) == other._seen(KEEPS_COURSE)

    def _seen(self, fields):
        """These inputs with `fields` at their defaults; the feet stage's switches also as whether any is on."""
        unseen = _without(self.settings, fields)
        return unseen, self.settings.plants(), self.ids, self.scene


def _without(settings, fields):
    return dataclasses.replace(settings, **{f: getattr(_DEFAULT, f) for f in fields})


def _uid(block):
    return None if block is None else block.session_uid


def inputs(ob, scene):
    st, fps = ob.walker, scene.render.fps / scene.render.fps_base
    ids = tuple(_uid(a) for a in st.walks().values()) + (_uid(st.terrain), _uid(st.path))
    return Inputs(bake_settings(st), ids, (fps, scene.frame_start))


def walk_keys(ob):
    """A digest of the keys and frame ranges of the rig's walks: an edit of an Action no object plays
    names no ID in the depsgraph's updates."""
    out = []
    for action in filter(None, ob.walker.walks().values()):
        out.append(tuple(action.frame_range))
        for slot in action.slots:
            bag = actions.channelbag(action, slot)
            for fc in bag.fcurves if bag else ():
                co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
                fc.keyframe_points.foreach_get("co", co)
                out.append((fc.data_path, fc.array_index, co.tobytes()))
    return hash(tuple(out))


@dataclass
class Preview:
    """One live rig's plan: its stages' records, the channels of every frame and what it was made from."""

    job: object
    measured: object
    course: object
    table: np.ndarray  # (F, channels) float32: output.channels' order, the object's channels (if any) first
    transform: list  # [(object property, its columns in the table)]: none with --root-motion bone
    bones: list  # [(pose bone property, the bones' indices in pose.bones, their columns in the table, the
    # rig's own values of every pose bone, a buffer for them)]
    pose: dict  # {pose bone property: every pose bone's own values}, read with the rig in its own pose
    inputs: Inputs
    watched: frozenset  # session_uid of the IDs whose edits make the plan stale
    walk_keys: int
    stale: bool = False
    span: tuple = dataclasses.field(init=False)  # the first frame and the last row, as Python floats

    def __post_init__(self):
        self.span = float(self.course.frames[0]), len(self.table) - 1.0

    def show(self, ob, frame):
        """Pose `ob` as the baked Action plays on `frame` (a float: subframes interpolate linearly, as its
        LINEAR keys do; before and after the bake its first and last pose hold, as its F-curves do)."""
        first, last = self.span
        t = min(max(frame - first, 0.0), last)
        i = int(t)
        row = self.table[i]
        if t > i:
            row = row + np.float32(t - i) * (self.table[i + 1] - row)
        for prop, columns in self.transform:
            setattr(ob, prop, row[columns].tolist())  # a list sets faster than an array
        for prop, bones, columns, own, values in self.bones:
            np.copyto(values, own)  # the bones Walker does not key hold their own pose, as under the bake
            values[bones] = row[columns]
            ob.pose.bones.foreach_set(prop, values)
        ob.update_tag(refresh=REFRESH)  # foreach_set tags nothing: the depsgraph must pose the rig again


def keep_own(preview, ob, own):
    """The rig's pose as it stands taken as its own, in `own` (the own_state whose pose `preview` shows),
    for the pose channels Walker does not key: a pose an animator gives them while live is shown, baked
    and kept when live goes off."""
    keyed = {prop: bones for prop, bones, *_ in preview.bones}
    for prop, values in own[1].items():
        if len(values) != len(ob.pose.bones) * len(DEFAULTS[prop]):  # bones added or removed: planned anew
            return
        now = np.empty_like(values)
        ob.pose.bones.foreach_get(prop, now)
        theirs = np.ones(len(now), dtype=bool)
        theirs[keyed.get(prop, [])] = False
        values[theirs] = now[theirs]


def kept(old, now):
    """Whether `old` still shows the rig as a plan made from the inputs `now` would (nothing it was made
    from changed, or only settings it does not show); it then holds `now`."""
    if old is None or old.stale or not (old.inputs == now or old.inputs.shows_as(now)):
        return False
    old.inputs = now
    return True


def plan(ob, scene, old=None, own=contextlib.nullcontext):
    """The rig's Preview on `scene`: `old` itself while nothing it was made from changed; with the read
    and course stages of `old` kept when only settings read after them changed; else planned anew, the
    rig read within `own(ob)`, which gives it its own pose and place back and yields that own_state, if
    it keeps one (a preview's pose is not the rig's: a bone the walks do not key, such as the root bone
    with --root-motion bone, plays its own)."""
    now = inputs(ob, scene)
    if kept(old, now):
        return old
    gaps = missing(ob)
    if gaps:
        them = "it" if len(gaps) == 1 else "them"
        raise WalkerError(
            f"armature '{ob.name}' needs {', '.join(gaps)} for its live preview; set {them} in the Walker panel"
        )
    st, settings = ob.walker, bake_settings(ob.walker)
    if old is not None and not old.stale and old.inputs.keeps_course(now):
        job, measured, course, pose = old.job, old.measured, old.course, old.pose
        job.settings = settings
    else:
        with own(ob) as state:
            job = prepare(ob, st.terrain, st.path, st.walks(), settings, scene)
            pose = (state or own_state(ob))[1]
        measured, course = survey(job)
    placed = place(job, measured, course)
    keyed = output.channels(job, course, placed)
    table = np.column_stack([values for _, _, _, values in keyed]).astype(np.float32)
    watched = frozenset(_uid(b) for b in (ob.data, st.terrain, st.terrain.data, st.path, st.path.data))
    layout = output.pose_layout(job)  # with --root-motion bone, the root's travel too
    first = table.shape[1] - layout.width  # the object's channels, before the pose's
    transform = [(path, slice(c[0], c[-1] + 1)) for path, c in _columns(keyed[:first]).items()]
    bones = _bone_columns(ob, layout, first, pose)
    return Preview(job, measured, course, table, transform, bones, pose, now, watched, walk_keys(ob))


def _columns(keyed):
    """{data path: its columns}, in the order of `keyed` (each path's side by side)."""
    out = {}
    for column, (path, _, _, _) in enumerate(keyed):
        out.setdefault(path, []).append(column)
    return out


def _bone_columns(ob, layout, first, pose):
    """Preview.bones: per pose bone property, the flat indices of the components `layout` keys in a
    buffer of every pose bone's, their columns in the table (the pose channels from column `first` on, in
    the layout's order), the rig's own values of every pose bone (`pose`) and the buffer."""
    by_prop = {}
    for bone, prop in layout.groups:
        sl, width = layout.slices[(bone, prop)], len(DEFAULTS[prop])
        flat, columns = by_prop.setdefault(prop, ([], []))
        flat += range(width * ob.pose.bones.find(bone), width * ob.pose.bones.find(bone) + width)
        columns += range(first + sl.start, first + sl.stop)
    return [
        (prop, np.array(flat), np.array(columns), pose[prop], np.empty_like(pose[prop]))
        for prop, (flat, columns) in by_prop.items()
    ]
