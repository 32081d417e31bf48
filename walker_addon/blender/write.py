"""Arrays into a new Action on the armature, written whole or not at all."""

import contextlib

import bpy
import numpy as np

from ..core.errors import WalkerError
from ..core.pose import DEFAULTS, PROPS
from . import actions


def check_action_name(name, replace, base_actions):
    """Refuse a name that is taken (unless replacing) or that belongs to a base walk."""
    if name in {a.name for a in base_actions}:  # a linked walk's too: its name would then pick the bake
        raise WalkerError(f"output Action '{name}' is one of the base walks; choose another --action-name")
    if local_action(name) is not None and not replace:
        raise WalkerError(f"an Action named '{name}' already exists; pass --replace or choose another --action-name")


def write_bake(ob, name, frames, channels, base_actions, check=None):
    """A new Action `name` keyed at `frames` with `channels` [(data_path, index, group, values)]; a
    channel given as (data_path, index, group, values, its own frames) is keyed at those instead.

    The new Action replaces the file's own of that name (`replacing`), assigned while `check()` (if
    given) runs with it playing; a failure or interruption also gives the armature the Action it had,
    so the file is left as it was.
    """
    ad = ob.animation_data
    before, state = (ad.action, ad.action_slot) if ad else None, own_state(ob)
    played = before[0] if before else None
    keep = [  # a linked walk is kept by its library
        a for a in base_actions if a == played and a.users == 1 and not a.use_fake_user and a.library is None
    ]
    try:
        with replacing(name, ob, "output", "--action-name") as (action, slot):
            curves = actions.CurveWriter(actions.channelbag(action, slot, create=True))
            for path, index, group, values, *own in channels:
                curves.write(path, index, own[0] if own else frames, values, group)
            actions.assign(ob, action, slot)
            if check is not None:
                check()
    except BaseException:
        _give_back(ob, before)
        put_state(ob, state)  # where the check's last frame left it, the Action it played gone
        raise
    for a in keep:  # the armature was its only user; keep it from being dropped on save
        a.use_fake_user = True
    return action


@contextlib.contextmanager
def replacing(name, ob, noun, option):
    """A new Action `name` for `ob`, yielded with its slot, in place of the file's own Action of that
    name: the old one steps aside under a free name while the block builds and checks the new one, and
    is removed only when the block ends well. A failure or interruption in it (KeyboardInterrupt
    included) removes the new Action and gives the old one its name back. (Building under the final
    name spares Blender copying a million keys again for a rename after they play.)"""
    old, action = local_action(name), None
    try:
        if old is not None:
            old.name = _free_name("walker.replaced")  # short: a name at Blender's length limit stays free
        action, slot = actions.new_action(name, ob)
        if action.name != name:
            raise WalkerError(f"could not name the {noun} Action '{name}'; choose a shorter {option}")
        yield action, slot
    except BaseException:
        if action is not None:
            bpy.data.actions.remove(action)
        if old is not None:
            old.name = name
        raise
    if old is not None:
        bpy.data.actions.remove(old)


def local_action(name):
    """The file's own Action `name`, or None. A linked one of that name is its library's, which keeps it
    (it cannot be renamed or removed here): the new Action takes the name beside it."""
    return bpy.data.actions.get((name, None))


def _free_name(base):
    """`base`, or `base.001`, `base.002` ...: the first name no Action has."""
    name, k = base, 0
    while local_action(name) is not None:
        k += 1
        name = f"{base}.{k:03d}"
    return name


def _give_back(ob, before):
    """Put back the armature's animation data as it was before a bake: (Action, slot), or none at all."""
    if before is None:
        ob.animation_data_clear()
        return
    actions.assign(ob, *before)


OBJECT_PROPS = ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle")


def own_state(ob):
    """(the object's transform, every pose bone's channels, the bones' names): what an Action playing
    on `ob` changes and leaves behind once it is gone."""
    pose = {}
    for prop in PROPS if ob.pose else ():
        pose[prop] = np.empty(len(ob.pose.bones) * len(DEFAULTS[prop]), dtype=np.float32)
        ob.pose.bones.foreach_get(prop, pose[prop])
    names = [b.name for b in ob.pose.bones] if ob.pose else []
    return {p: tuple(getattr(ob, p)) for p in OBJECT_PROPS}, pose, names


def put_state(ob, state):
    """Give `ob` back an own_state (None: leave it as it is); bones added since keep their pose, and
    bones renamed since are new ones."""
    if state is None:
        return
    transform, pose, names = state
    for prop, value in transform.items():
        setattr(ob, prop, value)
    now = [b.name for b in ob.pose.bones] if ob.pose else []
    for prop, values in pose.items():
        if names != now:
            values = _by_name(ob, prop, values, names, now)
        ob.pose.bones.foreach_set(prop, values)
    ob.update_tag()


def _by_name(ob, prop, values, names, now):
    """The channels `prop` of the pose bones `now`: their own `values` (of the bones `names`) for the
    bones in both, their current ones for the others."""
    width = len(DEFAULTS[prop])
    current = np.empty(len(now) * width, dtype=np.float32)
    ob.pose.bones.foreach_get(prop, current)
    mine, old, where = current.reshape(-1, width), values.reshape(-1, width), {n: i for i, n in enumerate(names)}
    for j, name in enumerate(now):
        if name in where:
            mine[j] = old[where[name]]
    return current
