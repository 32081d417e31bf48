"""A take's channels read on its frames, and a walk cycle written as a new cyclic Action."""

import bpy
import numpy as np

from ..core.errors import WalkerError
from . import actions, read


def take_curves(ob, take):
    """{(bone, prop, index): F-curve} of the pose channels the take keys for armature `ob`, checked."""
    if not read.keys_rig(take, ob):
        raise WalkerError(
            f"Action '{take.name}' keys no bone of armature '{ob.name}'; pick a take recorded on this rig"
        )
    curves, _ = read.walk_curves(take, ob, "take")
    read.check_keys(take, "take", curves)
    return curves


def keyed_frames(curves):
    """(first, last) whole frames the take's channels are keyed over."""
    span = read.key_span(curves) or (
        min(fc.keyframe_points[0].co.x for fc in curves.values()),
        max(fc.keyframe_points[-1].co.x for fc in curves.values()),
    )
    return int(np.ceil(span[0] - read.KEY_GAP)), int(np.floor(span[1] + read.KEY_GAP))


def sample(curves, frames):
    """{(bone, prop, index): values} of the take's channels on `frames`, as Blender evaluates them."""
    return read.CurveSampler(curves)(frames)


def write_cycle(ob, name, channels, n, old=None, check=None):
    """A new Action `name` for `ob`, keyed on frames 1 .. n with `channels` {(data path, index, group):
    values}, its frame range the cycle and marked cyclic, kept by a fake user; not assigned.

    `old`, the Action it replaces, steps aside under a free name while `check(curves)` (if given) runs
    on the new one's {(data path, index): F-curve}; only then is it removed. A failure or interruption
    before that removes the new Action and gives `old` its name back."""
    if old is not None:
        old.name = f"{name}.replaced"
    action = None
    try:
        action, slot = actions.new_action(name, ob)
        if action.name != name:
            raise WalkerError(f"could not name the new Action '{name}'; choose a shorter --name")
        bag = actions.channelbag(action, slot, create=True)
        writer = actions.CurveWriter(bag)
        frames = np.arange(1, n + 1, dtype=float)
        for (path, index, group), values in channels.items():
            writer.write(path, index, frames, values, group)
        action.frame_range = (1, n)
        action.use_frame_range = True
        action.use_cyclic = True
        action.use_fake_user = True
        if check is not None:
            check({(fc.data_path, fc.array_index): fc for fc in bag.fcurves})
    except BaseException:
        if action is not None:
            bpy.data.actions.remove(action)
        if old is not None:
            old.name = name
        raise
    if old is not None:
        bpy.data.actions.remove(old)
    return action


def check_name(name, take, replace):
    """Refuse the take's own name, and a name taken unless replacing; the Action to replace, or None."""
    if name == take.name:
        raise WalkerError(f"--name '{name}' is the take's own name; give the walk cycle a name of its own")
    old = bpy.data.actions.get((name, None))
    if old is not None and not replace:
        raise WalkerError(f"an Action named '{name}' already exists; pass --replace or choose another --name")
    return old
