"""Name patterns: which Actions are the five walks, and which bones carry the heel and toe points.

The rigs Walker knows are the JSON presets in the repository's ``presets/rigs/`` folder: each maps
roles (``hips``, ``thigh.L``, ``heel.L``, ...) to bone names, exactly (``bones``) or by regular
expressions (``patterns``), and says which role's head or tail is each heel and toe point
(``contacts``, alternatives in order). Contact detection and walk retargeting both use them.
"""

import json
import math
import os
import re

from ..presets import preset_path
from .errors import WalkerError
from .grounding import CONTACT_ROLES
from .pose import ROLES

# Tried in order; the first pattern matching exactly one Action wins.
WALK_PATTERNS = {
    "flat": [r"flat", r"level", r"^walk$", r"walk[_ .-]?(cycle|loop)?$"],
    "uphill": [r"up[_ .-]?hill", r"(^|[_ .-])up($|[_ .-])", r"ascend|climb"],
    "downhill": [r"down[_ .-]?hill", r"(^|[_ .-])down($|[_ .-])", r"descend"],
    "cross_left_high": [r"cross[_ .-]?left[_ .-]?high", r"left[_ .-]?high", r"cross[_ .-]?l($|[_ .-])"],
    "cross_right_high": [r"cross[_ .-]?right[_ .-]?high", r"right[_ .-]?high", r"cross[_ .-]?r($|[_ .-])"],
}

_PRESETS = []
# The roles a walk retargets, parents first (the heel and toe-end roles only place contact points).
ROLES_RETARGET = ("hips", "spine", "chest", "neck", "head") + tuple(
    f"{r}.{s}" for s in "LR" for r in ("upper_arm", "forearm", "thigh", "shin", "foot", "toe")
)


def rig_presets():
    """The rig presets of presets/rigs/*.json, in their 'order' (then file name)."""
    if not _PRESETS:
        found = []
        for fn in sorted(os.listdir(preset_path("rigs"))):
            if fn.endswith(".json"):
                with open(preset_path("rigs", fn), encoding="utf-8") as fh:
                    data = json.load(fh)
                data["file"] = fn
                found.append(data)
        _PRESETS.extend(sorted(found, key=lambda d: (d.get("order", 1000), d["file"])))
    return list(_PRESETS)


def bone_map(preset, bone_names):
    """{role: bone} of the preset's roles that this rig has: exact names, or the first pattern of a
    role that matches exactly one bone (case-insensitive)."""
    names = set(bone_names)
    out = {role: bone for role, bone in preset.get("bones", {}).items() if bone in names}
    out.update(_unique_matches(bone_names, preset.get("patterns", {})))
    return out


def preset_contacts(preset, mapping):
    """{contact role: (bone, end)} from the preset's first alternative the rig has, or None."""
    out = {}
    for role in CONTACT_ROLES:
        options = preset["contacts"][role]
        for spec in [options] if isinstance(options, str) else options:
            bone_role, _, end = spec.rpartition(":")
            if bone_role in mapping:
                out[role] = (mapping[bone_role], end)
                break
        else:
            return None
    return out


def match_rig(bone_names):
    """(preset, {role: bone}, {contact role: (bone, end)}) of the first preset whose heel and toe
    points this rig has, or None."""
    for preset in rig_presets():
        mapping = bone_map(preset, bone_names)
        points = preset_contacts(preset, mapping)
        if points is not None:
            return preset, mapping, points
    return None


def guess_walks(action_names):
    """{role: action name} for the roles whose patterns pick out exactly one name."""
    return _unique_matches(action_names, WALK_PATTERNS)


def walk_matches(role, action_names):
    """The Action names any of the role's patterns matches."""
    return [n for n in action_names if any(re.search(p, n, re.IGNORECASE) for p in WALK_PATTERNS[role])]


def _unique_matches(names, patterns_by_role):
    """{role: name} where one of the role's patterns, tried in order, matches exactly one name."""
    found = {}
    for role, patterns in patterns_by_role.items():
        for pat in patterns:
            hits = [n for n in names if re.search(pat, n, re.IGNORECASE)]
            if len(hits) == 1:
                found[role] = hits[0]
                break
    return found


ENDS = ("head", "tail")
SOLE = "sole"  # a point on the walks' ground that Walker derives from the motion (core/feet/soles.py)
HIERARCHY = "found from the hierarchy"  # where the points came from for a rig whose names no preset knows


def source_text(source):
    """Where the heel and toe points came from, as the command line says it: 'the Mixamo bone names',
    or the legs found from the hierarchy."""
    return source if source.startswith(HIERARCHY) else f"the {source} bone names"


def parse_point(spec, bone_names, role):
    """'BONE:head', 'BONE:tail', 'BONE:sole' or 'BONE:X/Y/Z' (an offset from the bone's head along its
    own axes) -> (bone, end), checked against the rig; end is the offset as an (x, y, z) tuple."""
    bone, sep, end = spec.rpartition(":")
    offset = _offset(end)
    if not sep or (end not in (*ENDS, SOLE) and offset is None):
        raise WalkerError(f"contact {role}='{spec}' must be BONE:head, BONE:tail, BONE:sole or BONE:X/Y/Z")
    if bone not in bone_names:
        raise WalkerError(f"contact {role}: the armature has no bone '{bone}'; pass --contacts with its bones")
    return bone, offset or end


def _offset(text):
    """'X/Y/Z' -> (x, y, z) finite floats, else None."""
    parts = text.split("/")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        return None
    return values if len(values) == 3 and all(map(math.isfinite, values)) else None


def point_spec(bone, end):
    """The --contacts text of a point: 'BONE:head', or 'BONE:X/Y/Z' for an offset."""
    return f"{bone}:{end}" if isinstance(end, str) else f"{bone}:" + "/".join(f"{v:.6g}" for v in end)


def resolve_contacts(bone_names, given=None):
    """(preset name, {role: (bone, end)}): the given points, else the first preset the rig has (end
    SOLE where the preset derives the point from the motion)."""
    if given:
        missing = [r for r in CONTACT_ROLES if r not in given]
        if missing:
            raise WalkerError(f"--contacts lacks {', '.join(missing)}; give all of {', '.join(CONTACT_ROLES)}")
        return "given", {r: parse_point(given[r], bone_names, r) for r in CONTACT_ROLES}
    found = match_rig(list(bone_names))
    if found is not None:
        return found[0]["name"], found[2]
    raise WalkerError(
        "cannot find heel and toe bones on this armature; pass --contacts "
        "left_heel=BONE:head,left_toe=BONE:tail,right_heel=BONE:head,right_toe=BONE:tail "
        "(BONE:sole for a point Walker finds on the ground under that bone)"
    )


def check_roles(walks):
    """{role: Action} of the walks given: roles of ROLES, the flat walk's among them; any slope walk
    may be left out (None or absent)."""
    unknown = [r for r in walks if r not in ROLES]
    if unknown:
        raise WalkerError(f"unknown walk role(s) {', '.join(map(repr, unknown))}; the roles are {', '.join(ROLES)}")
    if walks.get("flat") is None:
        raise WalkerError("no Action for the flat walk; give one (the slope walks may be left out)")
    return {r: walks[r] for r in ROLES if walks.get(r) is not None}
