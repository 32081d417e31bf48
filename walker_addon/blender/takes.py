"""A take's channels read on its frames, and a walk cycle written as a new cyclic Action."""

import numpy as np

from ..core.errors import WalkerError
from . import actions, read, write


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


def write_cycle(ob, name, channels, n, check=None):
    """A new Action `name` for `ob`, keyed on frames 1 .. n with `channels` {(data path, index, group):
    values}, its frame range the cycle and marked cyclic, kept by a fake user; not assigned. It replaces
    the file's own Action of that name once `check(curves)` (if given) passes on the new one's
    {(data path, index): F-curve} (write.replacing)."""
    with write.replacing(name, ob, "new", "--name") as (action, slot):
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
    return action


def check_name(name, take, replace):
    """Refuse the take's own name, and a name taken unless replacing."""
    if name == take.name:
        raise WalkerError(f"--name '{name}' is the take's own name; give the walk cycle a name of its own")
    if write.local_action(name) is not None and not replace:
        raise WalkerError(f"an Action named '{name}' already exists; pass --replace or choose another --name")
