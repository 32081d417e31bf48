"""A bake of a rig driven by controls (core/driven.py): the skeleton's walks read from Blender's own
posing of the rig, and the controls' channels worked out from the baked skeleton."""

from dataclasses import dataclass

import bpy
import numpy as np

from ..blender import driven as blender_driven
from ..blender.read import CurveSampler
from ..core import driven
from ..core.driven import RIGID, offset_name, rigid_inverse
from ..core.feet.channels import put_rotation, rotation_prop
from ..core.feet.legs import Leg, solve_leg
from ..core.fk import armature_matrices, bone_point
from ..core.pose import PROPS, ROLES, Layout
from ..core.rotations import mode_matrix
from . import motion


@dataclass
class Driven:
    """What the write stage needs of a driven rig beyond the skeleton's bake."""

    drive: driven.Drive
    controls: Layout  # the controls' channels the walks key, blended as bones' channels are
    curves: dict  # role -> the read.CurveSampler of its walk's channels (the controls')
    offsets: Layout  # each placing control's sampled offsets (offset_name), blended the same way
    anchors: dict  # placing control -> the skeleton bone its basis frame moves with (None: the armature)


def read_walks(ob, drive, walks, curves, ranges):
    """(the skeleton's fk.Rig, {role: its walk's CycleSampler}, the skeleton's keyed (bone, prop)
    groups, Driven): every walk posed by Blender on its sample_times, the skeleton's channels and the
    placing controls' offsets worked out from the poses."""
    rig = blender_driven.skeleton_rig(ob, drive.skeleton)
    ranges = dict(zip(ROLES, ranges))
    parents = {c: ob.data.bones[c].parent for c, _, _ in drive.placing}
    bones = list(dict.fromkeys([*drive.skeleton, *parents, *(p.name for p in parents.values() if p)]))
    at_rest = [] if drive.root in {b for c in curves.values() for b, _, _ in c} else [drive.root]
    posed = {
        role: dict(zip(bones, driven.rigid(np.moveaxis(m, 1, 0))))  # bone -> (n, 4, 4), scale left out
        for role, m in blender_driven.posed(ob, walks, ranges, bones, at_rest).items()
    }
    for pose in posed.values():
        _rest_legs(rig, drive, pose)
    frames = {c: {r: _basis_frame(ob, pose, c, parents[c]) for r, pose in posed.items()} for c in parents}
    anchors = {c: _anchor(drive, posed, frames[c]) for c in parents}
    samplers = {
        r: driven.CycleSampler(*ranges[r], _skeleton_channels(rig, pose) | _offsets(drive, pose, frames, anchors, r))
        for r, pose in posed.items()
    }
    skeleton = {(b, p) for b in drive.skeleton for p in RIGID}
    offsets = Layout([(offset_name(c, w), p) for c, _, _ in drive.placing for w in "DF" for p in RIGID])
    controls = {r: CurveSampler(curves[r]) for r in walks}
    return rig, samplers, skeleton, Driven(drive, _control_layout(ob, drive, curves), controls, offsets, anchors)


def _rest_legs(rig, drive, pose):
    """Each leg whose foot a control moves (an IK leg) of one walk's poses {bone: (n, 4, 4)} solved
    again, in place, at its rest lengths to reach the ankle where Blender put it: a rig's IK may shorten
    the leg's bones toward a straight leg (Rigify's ik_stretch), which Walker's leg IK, keeping the
    lengths the walks give, takes for a leg too short to reach (15 mm at a lift-off). Blender's IK
    puts the foot where its control does, whatever the lengths."""
    for _, bone, moves in drive.placing:
        foot = rig.index(bone)
        shin = int(rig.parents[foot])
        thigh = int(rig.parents[shin]) if shin >= 0 else -1
        if not moves or thigh < 0:
            continue
        mats = {b: pose[rig.names[b]] for b in (thigh, shin, foot)}
        heads = rig.rest[[thigh, shin, foot], :3, 3]
        lengths = tuple(np.linalg.norm(np.diff(heads, axis=0), axis=1))
        solved, _ = solve_leg(mats, Leg(thigh, shin, foot, None), mats[foot][:, :3, 3], mats[foot][:, :3, :3], lengths)
        pose.update({rig.names[b]: m for b, m in solved.items()})


def _basis_frame(ob, pose, control, parent):
    """(n, 4, 4) the frame a control's basis turns in, as posed: parent pose @ parent rest⁻¹ @ rest."""
    rest = np.array(ob.data.bones[control].matrix_local)
    if parent is None:
        return np.broadcast_to(rest, (len(next(iter(pose.values()))), 4, 4))
    return pose[parent.name] @ rigid_inverse(np.array(parent.matrix_local)) @ rest


def _anchor(drive, posed, frames):
    """The skeleton bone (None: the armature) a control's basis frame moves with, over every walk."""
    at = driven.anchor(
        np.concatenate([frames[r] for r in posed]),
        np.stack([np.concatenate([posed[r][b] for r in posed]) for b in drive.skeleton], axis=1),
    )
    return None if at < 0 else drive.skeleton[at]


def _offsets(drive, pose, frames, anchors, role):
    """{(name, prop, index): (n,)} each placing control's offsets on one walk's poses: "D", from the
    control to the skeleton bone it places, and "F", from its anchor to its basis frame."""
    out = {}
    for control, bone, _ in drive.placing:
        base = np.eye(4) if anchors[control] is None else pose[anchors[control]]
        out |= _rigid(offset_name(control, "D"), rigid_inverse(pose[control]) @ pose[bone])
        out |= _rigid(offset_name(control, "F"), rigid_inverse(base) @ frames[control][role])
    return out


def _skeleton_channels(rig, pose):
    """{(bone, prop, index): (n,)} of the skeleton's basis channels on one walk's poses {bone: (n, 4, 4)}."""
    bases = driven.locals_of(rig.parents, rig.rest, np.stack([pose[b] for b in rig.names], axis=1))
    out = {}
    for b, name in enumerate(rig.names):
        out |= _rigid(name, bases[:, b])
    return out


def _rigid(name, mats):
    """{(name, prop, index): (n,)} of rigid matrices (n, 4, 4) as location and quaternion channels."""
    return {
        (name, prop, i): values[:, i]
        for prop, values in driven.rigid_channels(mats).items()
        for i in range(values.shape[1])
    }


def _control_layout(ob, drive, curves):
    """The Layout of the controls' (bone, prop) groups any walk keys (bones of the rig's helper
    prefixes left out: their constraints overwrite them), of the placing controls' location and
    rotation, and the root's, in the rig's bone order; groups a walk leaves unkeyed play the rig's
    current pose, the root its rest (where it stands is the bake's: on it, or at rest under the
    object carrying the travel, never where a former Action left it)."""
    groups = {(b, p) for c in curves.values() for b, p, _ in c if not b.startswith(drive.helpers)}
    for control, moves in [(c, moves) for c, _, moves in drive.placing] + [(drive.root, True)]:
        pb = ob.pose.bones[control]
        groups |= {(control, rotation_prop(pb.rotation_mode))} | ({(control, "location")} if moves else set())
    order = {n: i for i, n in enumerate(ob.pose.bones.keys())}
    groups = sorted(groups, key=lambda g: (order[g[0]], PROPS.index(g[1])))
    fill = {(b, p): tuple(getattr(ob.pose.bones[b], p)) for b, p in groups if b != drive.root}
    return Layout(groups, fill)


def control_channels(job, course, placed, carried=None):
    """[(data path, index, group, values (F,))] of the controls: each group of job.driven.controls
    blended in control space with the course's weights (motion.blend), then each placing control set
    from where the bake put the skeleton bone it places; with `carried` (F, 4, 4), the travel along
    the path in the armature's standing frame, the root bone carrying it (everything of the rig
    follows the root, so the other controls' channels are those of the object carrying it)."""
    d = job.driven
    pose = motion.blend(job, None, course, d.controls, d.curves)
    if carried is not None:
        _carry(job.armature.pose.bones[d.drive.root], d.controls, pose, carried)
    offsets = motion.blend(job, None, course, d.offsets, job.samplers)
    rig = job.rig
    mats = armature_matrices(rig, job.layout, placed.pose, range(len(rig.names)))
    for control, bone, moves in d.drive.placing:
        a = d.anchors[control]
        base = np.eye(4) if a is None else mats[rig.index(a)]
        frame = base @ _offset(d.offsets, offsets, offset_name(control, "F"))
        basis = driven.placed_bases(
            mats[rig.index(bone)], _offset(d.offsets, offsets, offset_name(control, "D")), frame
        )
        _put(job.armature.pose.bones[control], d.controls, pose, basis, moves)
    out = []
    for bone, prop in d.controls.groups:
        sl = d.controls.slices[(bone, prop)]
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'
        out += [(path, i, bone, pose[:, sl.start + i]) for i in range(sl.stop - sl.start)]
    return out


def _offset(layout, values, name):
    return driven.rigid_matrices(
        values[:, layout.slices[(name, "location")]], values[:, layout.slices[(name, "rotation_quaternion")]]
    )


def _carry(pb, layout, pose, carried):
    """Put the travel `carried` (F, 4, 4) on the root bone `pb` on top of its blended basis: its pose
    carried @ rest @ basis is rest @ (rest⁻¹ @ carried @ rest @ basis)."""
    rest = np.array(pb.bone.matrix_local)
    rot = layout.slices[(pb.name, rotation_prop(pb.rotation_mode))]
    own = np.zeros((len(pose), 4, 4))
    own[:, :3, :3] = mode_matrix(pose[:, rot], pb.rotation_mode)
    own[:, :3, 3] = pose[:, layout.slices[(pb.name, "location")]]
    own[:, 3, 3] = 1.0
    _put(pb, layout, pose, rigid_inverse(rest) @ carried @ rest @ own, True)


def _put(pb, layout, pose, basis, moves):
    """Write basis matrices (F, 4, 4) into a control's columns of `pose`: its rotation in its mode,
    next to the blended values, and its location where the control moves."""
    put_rotation(pose, layout.slices[(pb.name, rotation_prop(pb.rotation_mode))], pb.rotation_mode, basis[:, :3, :3])
    if moves:
        pose[:, layout.slices[(pb.name, "location")]] = basis[:, :3, 3]


def deform_points(ob, rig, deform, points):
    """The skeleton's (bone, end) `points` as points on the deform bones the mesh follows, which the
    playback check measures: each an offset on the deform bone of its bone's name (`deform`: the
    prefixes swapped, ORG-toe.L -> DEF-toe.L), or of its nearest ancestor's in the skeleton where it
    has none (ORG-heel.02.L -> DEF-foot.L)."""
    skeleton, deforming = deform
    out = []
    for bone, end in points:
        b = rig.index(bone)
        at = np.append(bone_point(rig, {b: rig.rest[b][None]}, b, end)[0], 1.0)
        while b >= 0 and rig.names[b].replace(skeleton, deforming, 1) not in ob.data.bones:
            b = int(rig.parents[b])
        if b < 0:
            out.append((bone, end))
            continue
        onto = ob.data.bones[rig.names[b].replace(skeleton, deforming, 1)]
        out.append((onto.name, tuple(float(v) for v in (rigid_inverse(np.array(onto.matrix_local)) @ at)[:3])))
    return out
