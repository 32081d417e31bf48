"""Arrays into a new Action on the armature, written whole or not at all."""

import bpy

from ..core.errors import WalkerError
from . import actions


def check_action_name(name, replace, base_actions):
    """Refuse a name that is taken (unless replacing) or that belongs to a base walk."""
    old = bpy.data.actions.get(name)
    if old is None:
        return
    if old in base_actions:
        raise WalkerError(f"output Action '{name}' is one of the base walks; choose another --action-name")
    if not replace:
        raise WalkerError(f"an Action named '{name}' already exists; pass --replace or choose another --action-name")


def write_bake(ob, name, frames, channels, base_actions):
    """A new Action `name` keyed at `frames` with `channels` [(data_path, index, group, values)]; a
    channel given as (data_path, index, group, values, its own frames) is keyed at those instead.

    It is built under a free name and only renamed over an Action it replaces once complete, so a
    failure leaves the file as it was.
    """
    action, slot = actions.new_action(name + ".walker", ob)
    try:
        bag = actions.channelbag(action, slot, create=True)
        for path, index, group, values, *own in channels:
            actions.write_fcurve(bag, path, index, own[0] if own else frames, values, group)
    except BaseException:
        bpy.data.actions.remove(action)
        raise
    old = bpy.data.actions.get(name)
    if old is not None:
        bpy.data.actions.remove(old)
    action.name = name
    keep = [a for a in base_actions if a.users == 1 and not a.use_fake_user and ob.animation_data
            and ob.animation_data.action == a]
    for a in keep:  # the armature was its only user; keep it from being dropped on save
        a.use_fake_user = True
    actions.assign(ob, action, slot)
    if action.name != name:
        raise WalkerError(f"could not name the output Action '{name}'")
    return action
