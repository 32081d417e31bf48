"""What a crowd's walkers may not share, checked before any is baked: the one check of the command line's
--walkers and of a job file's [[crowd]] entries. Free of bpy (the standard library and
walker_addon.choices), so the job file is checked without it."""

from dataclasses import dataclass

from walker_addon.choices import default_action_name

BY_DEFAULT = f"the default, {default_action_name('<armature>')}"  # where an unnamed bake's Action name comes from


@dataclass(frozen=True)
class Walker:
    """One walker of a crowd, as far as its bake's clashes go."""

    armature: str  # the armature's name
    action: str  # the Action its bake writes
    named_by: str  # where that name comes from: "action_name", BY_DEFAULT, ...
    walks: dict  # role -> its base walk's name, for the walks known


def clash(walkers, where, noun):
    """The first way one walker's bake would undo another's, as an error line, or None: an armature
    walking twice (its second bake would replace its first), two walkers writing one Action, or a walker
    writing another's base walk (--replace would replace it, or the second of them is refused once the first is baked).
    A line starts with `where` and names walkers as `noun` and their place: "--walkers items 1 and 2",
    "crowd 1: walkers 1 and 2"."""
    walking, written = {}, {}
    for k, walker in enumerate(walkers, 1):
        j = walking.setdefault(walker.armature, k)
        if j != k:
            return (
                f"{where}{noun}s {j} and {k} both walk armature '{walker.armature}'; each armature walks once per crowd"
            )
    for k, walker in enumerate(walkers, 1):
        j = written.setdefault(walker.action, k)
        if j != k:
            return (
                f"{where}{noun}s {j} and {k} both write Action '{walker.action}' ({noun} {j}: "
                f"{walkers[j - 1].named_by}; {noun} {k}: {walker.named_by}), so one bake would replace the "
                "other; give each walker its own action_name"
            )
    for j, other in enumerate(walkers, 1):
        for role, walk in other.walks.items():
            k = written.get(walk)
            if k is not None and k != j:  # a walker's own base walk is refused by its bake
                return (
                    f"{where}{noun} {k} writes Action '{walk}' ({walkers[k - 1].named_by}), {noun} {j}'s "
                    f"{role.replace('_', ' ')} walk; give {noun} {k} another action_name"
                )
    return None
