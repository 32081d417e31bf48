"""A bake of a rig driven by controls (core/driven.py): the skeleton's walks read from Blender's own
posing of the rig, and the controls' channels worked out from the baked skeleton."""

from dataclasses import dataclass

import bpy
import numpy as np

from ..blender import driven as blender_driven
from ..blender.read import CurveSampler
from ..core import driven
from ..core.driven import RIGID, offset_name
from ..core.feet.channels import put_rotation, rotation_prop
from ..core.fk import armature_matrices
from ..core.pose import PROPS, ROLES, Layout
from . import motion


@dataclass
class Driven:
    """What the write stage needs of a driven rig beyond the skeleton's bake."""

    drive: driven.Drive
    controls: Layout  # the controls' channels the walks key, blended as bones' channels are
    curves: dict  # role -> the read.CurveSampler of its walk's channels (the controls')
    offsets: Layout  # each placing control's sampled offsets (offset_name), blended the same way
    anchors: dict  # placing control -> the skeleton bone its basis frame follows (-1: the armature)


def read_walks(ob, drive, walks, curves, ranges, scene):
    """(the skeleton's fk.Rig, {role: its walk's CycleSampler}, the skeleton's keyed (bone, prop)
    groups, Driven): every walk posed by Blender on its sample_times, the skeleton's channels and the
    placing controls' offsets worked out from the poses."""
    rig = blender_driven.skeleton_rig(ob, drive.skeleton)
    parents = {c: ob.data.bones[c].parent for c, _, _ in drive.placing}
    bones = list(dict.fromkeys([*drive.skeleton, *parents, *(p.name for p in parents.values() if p)]))
    at = {b: i for i, b in enumerate(bones)}
    ranges_by = dict(zip(ROLES, ranges))
    posed = blender_driven.posed(ob, walks, ranges_by, bones, scene)
    skel = [at[b] for b in drive.skeleton]
    frames = {c: {r: _basis_frame(ob, m, at, c, parents[c]) for r, m in posed.items()} for c in parents}
    anchors = {
        c: driven.anchor(np.concatenate(list(f.values())), np.concatenate([m[:, skel] for m in posed.values()]))
        for c, f in frames.items()
    }
    samplers = {}
    for role, m in posed.items():
        channels = _skeleton_channels(rig, m[:, skel])
        for control, bone, _ in drive.placing:
            offset = np.linalg.inv(driven.rigid(m[:, at[control]])) @ driven.rigid(m[:, at[bone]])
            a = anchors[control]
            base = np.eye(4) if a < 0 else driven.rigid(m[:, skel[a]])
            channels |= _rigid(offset_name(control, "D"), offset)
            channels |= _rigid(offset_name(control, "F"), np.linalg.inv(base) @ frames[control][role])
        samplers[role] = driven.CycleSampler(*ranges_by[role], channels)
    keyed = {(b, p) for b in drive.skeleton for p in RIGID}
    offsets = Layout([(offset_name(c, w), p) for c, _, _ in drive.placing for w in "DF" for p in RIGID])
    controls = {r: CurveSampler(curves[r]) for r in walks}
    return rig, samplers, keyed, Driven(drive, _control_layout(ob, drive, curves), controls, offsets, anchors)


def _basis_frame(ob, mats, at, control, parent):
    """(n, 4, 4) the frame a control's basis turns in, as posed: parent pose @ parent rest⁻¹ @ rest."""
    rest = np.array(ob.data.bones[control].matrix_local)
    if parent is None:
        return np.broadcast_to(rest, (len(mats), 4, 4))
    return driven.rigid(mats[:, at[parent.name]]) @ np.linalg.inv(np.array(parent.matrix_local)) @ rest


def _skeleton_channels(rig, mats):
    """{(bone, prop, index): (n,)} of the skeleton's basis channels on the posed matrices (n, B, 4, 4)."""
    bases = driven.locals_of(rig.parents, rig.rest, mats)
    out = {}
    for b, name in enumerate(rig.names):
        out |= _rigid(name, bases[:, b])
    return out


def _rigid(name, mats):
    return {
        (name, prop, i): values[:, i]
        for prop, values in driven.rigid_channels(driven.rigid(mats)).items()
        for i in range(values.shape[1])
    }


def _control_layout(ob, drive, curves):
    """The Layout of the controls' (bone, prop) groups any walk keys (bones of the rig's helper
    prefixes left out: their constraints overwrite them) and of the placing controls' location and
    rotation, in the rig's bone order; groups a walk leaves unkeyed play the rig's current pose."""
    groups = {(b, p) for c in curves.values() for b, p, _ in c if not b.startswith(drive.helpers)}
    for control, _, moves in drive.placing:
        pb = ob.pose.bones[control]
        groups |= {(control, rotation_prop(pb.rotation_mode))} | ({(control, "location")} if moves else set())
    order = {n: i for i, n in enumerate(ob.pose.bones.keys())}
    groups = sorted(groups, key=lambda g: (order[g[0]], PROPS.index(g[1])))
    fill = {(b, p): tuple(getattr(ob.pose.bones[b], p)) for b, p in groups}
    return Layout(groups, fill)


def control_channels(job, course, placed):
    """[(data path, index, group, values (F,))] of the controls: each group of job.driven.controls
    blended in control space with the course's weights (motion.blend), then each placing control set
    from where the bake put the skeleton bone it places."""
    d = job.driven
    pose = motion.blend(job, None, course, d.controls, d.curves)
    offsets = motion.blend(job, None, course, d.offsets, job.samplers)
    rig = job.rig
    mats = armature_matrices(rig, job.layout, placed.pose, range(len(rig.names)))
    for control, bone, moves in d.drive.placing:
        a = d.anchors[control]
        base = np.eye(4) if a < 0 else mats[a]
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


def _put(pb, layout, pose, basis, moves):
    """Write basis matrices (F, 4, 4) into a control's columns of `pose`: its rotation in its mode,
    next to the blended values, and its location where the control moves."""
    put_rotation(pose, layout.slices[(pb.name, rotation_prop(pb.rotation_mode))], pb.rotation_mode, basis[:, :3, :3])
    if moves:
        pose[:, layout.slices[(pb.name, "location")]] = basis[:, :3, 3]
