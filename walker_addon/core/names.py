"""Name patterns: which Actions are the five walks, and which bones carry the heel and toe points."""

import re

from .contact import CONTACT_ROLES
from .errors import WalkerError
from .pose import ROLES

# Tried in order; the first pattern matching exactly one Action wins.
WALK_PATTERNS = {
    "flat": [r"flat", r"level", r"^walk$", r"walk[_ .-]?(cycle|loop)?$"],
    "uphill": [r"up[_ .-]?hill", r"(^|[_ .-])up($|[_ .-])", r"ascend|climb"],
    "downhill": [r"down[_ .-]?hill", r"(^|[_ .-])down($|[_ .-])", r"descend"],
    "cross_left_high": [r"cross[_ .-]?left[_ .-]?high", r"left[_ .-]?high", r"cross[_ .-]?l($|[_ .-])"],
    "cross_right_high": [r"cross[_ .-]?right[_ .-]?high", r"right[_ .-]?high", r"cross[_ .-]?r($|[_ .-])"],
}

# Heel and toe points of rigs Walker knows, tried in order; the first whose bones all exist wins.
CONTACT_PRESETS = {
    "Walker demo": ("heel.L:head", "toe.L:tail", "heel.R:head", "toe.R:tail"),
    "Rigify metarig": ("heel.02.L:head", "toe.L:tail", "heel.02.R:head", "toe.R:tail"),
    "Rigify generated": ("ORG-heel.02.L:head", "ORG-toe.L:tail", "ORG-heel.02.R:head", "ORG-toe.R:tail"),
}


def guess_walks(action_names):
    """{role: action name} for the roles whose patterns pick out exactly one name."""
    found = {}
    for role, patterns in WALK_PATTERNS.items():
        for pat in patterns:
            hits = [n for n in action_names if re.search(pat, n, re.IGNORECASE)]
            if len(hits) == 1:
                found[role] = hits[0]
                break
    return found


def parse_point(spec, bone_names, role):
    """'BONE:head' or 'BONE:tail' -> (bone, end), checked against the rig."""
    bone, sep, end = spec.rpartition(":")
    if not sep or end not in ("head", "tail"):
        raise WalkerError(f"contact {role}='{spec}' must be BONE:head or BONE:tail")
    if bone not in bone_names:
        raise WalkerError(f"contact {role}: the armature has no bone '{bone}'; pass --contacts with its bones")
    return bone, end


def resolve_contacts(bone_names, given=None):
    """(preset name, {role: (bone, end)}): the given points, else the first preset the rig has."""
    if given:
        missing = [r for r in CONTACT_ROLES if r not in given]
        if missing:
            raise WalkerError(f"--contacts lacks {', '.join(missing)}; give all of {', '.join(CONTACT_ROLES)}")
        return "given", {r: parse_point(given[r], bone_names, r) for r in CONTACT_ROLES}
    for preset, specs in CONTACT_PRESETS.items():
        pts = [s.rpartition(":") for s in specs]
        if all(b in bone_names for b, _, _ in pts):
            return preset, {r: (b, e) for r, (b, _, e) in zip(CONTACT_ROLES, pts)}
    raise WalkerError(
        "cannot find heel and toe bones on this armature; pass --contacts "
        "left_heel=BONE:head,left_toe=BONE:tail,right_heel=BONE:head,right_toe=BONE:tail")


def check_roles(mapping, what):
    missing = [r for r in ROLES if not mapping.get(r)]
    if missing:
        raise WalkerError(f"no {what} for the {', '.join(missing)} walk(s)")
