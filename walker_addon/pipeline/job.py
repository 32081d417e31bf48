"""One bake's inputs: the settings, and the rig, walks, terrain and path checked and read into arrays."""

import math
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..blender import driven, read
from ..choices import AXES, HOLES, ROOT_MOTION, VERIFY
from ..core import gait, names, sync
from ..core.errors import WalkerError
from ..core.feet.channels import rotation_prop
from ..core.feet.hierarchy import chain_text, find_chains
from ..core.feet.legs import feet_and_toes, find_legs
from ..core.feet.soles import heel_corners, invented_tail, soles
from ..core.fk import armature_matrices, bone_point, times
from ..core.grounding import CONTACT_ROLES
from ..core.pose import PROPS, ROLES, Layout
from ..core.rotations import unit
from .drive import read_walks as drive_walks
from .settings import Settings

CORRIDOR_MARGIN = 0.5  # metres of ground past the walks' reach: a foot locked on a turn, the body's lean
MAX_CYCLE = 5_000  # frames: a walk cycle is about a second; 5,000 frames is over 3 minutes at 24 fps


@dataclass
class Job:
    """One bake's inputs, checked and read into arrays."""

    armature: object
    walks: dict  # role -> Action, of the walks given (the flat one and any slope walks)
    settings: Settings
    rig: object
    preset: str
    contacts: dict  # role -> (bone index, "head" | "tail" | (x, y, z) offset along the bone's axes)
    curves: dict  # role -> {(bone, prop, index): F-curve}, of the walks given
    keys: dict  # role -> {(bone, prop, index): its keys' (frame, value) pairs}, as read.check_keys read them
    layout: Layout
    ranges: list  # each walk's (frame_start, frame_end), in ROLES order (a walk left out: the flat one's)
    tilt: np.ndarray  # the object's rotation without its heading
    upright: np.ndarray  # tilt and scale: armature space into the world's orientation at heading 0
    legs: list  # per foot, its thigh, shin, foot and toe bones for leg IK (None: none found)
    terrain: object  # the terrain's Blender object, `ground` its triangles on the current frame
    ground: object
    route: object
    fps: float
    f0: int
    warnings: list
    root: int | None = None  # with --root-motion bone, the top-level bone that carries the travel
    driven: object = None  # for a rig driven by controls, drive.Driven: `rig` is then its skeleton
    warps: list = field(default_factory=lambda: [None] * len(ROLES))  # per walk its phase map's knots, eq. 9c
    sampled: dict = field(default_factory=dict, repr=False)  # phases' bytes -> job.sample's arrays
    samplers: dict = field(default_factory=dict, repr=False)  # role -> its walk's read.CurveSampler

    def over_both_feet(self):
        """The bones over both feet's heel and toe points: the root, the pelvis and what lies between."""
        return over_feet(self.rig, self.contacts.values())

    @property
    def cycle(self):
        return self.ranges[0][1] - self.ranges[0][0]

    @property
    def left_out(self):
        """The walks left out, in ROLES order: the course's weights give theirs to the walks below."""
        return tuple(r for r in ROLES if r not in self.walks)

    def walk_phases(self, phase):
        """(5, n) each walk's own phase at the flat walk's phases (n,): by the walk's phase map once
        cycles.measure has brought it in step (eq. 9c), else the same phases."""
        return np.array([phase if knots is None else sync.warp(phase, knots) for knots in self.warps])

    def sample(self, phase, layout=None, samplers=None):
        """(5, n, width) walk samples at the flat walk's phases, each walk at its own phase
        (walk_phases), and the (5, width) keyed masks (fresh copies: the walks are evaluated once per
        set of phases, as strides and warnings ask for the same ones). A walk left out holds the flat
        walk's samples in its place, which its weight of 0 leaves out of every blend (Course.weights).
        In the job's own layout from its walks' samplers, or in `layout` from `samplers` {role: sampler}."""
        layout = layout or self.layout
        phases = self.walk_phases(np.asarray(phase, dtype=float))
        key = (id(layout), phases.tobytes())
        if key not in self.sampled:
            if samplers is None:
                for r in self.walks:
                    if r not in self.samplers:
                        self.samplers[r] = read.CurveSampler(self.curves[r], self.keys[r])
                samplers = self.samplers
            out = {
                r: layout.assemble(samplers[r](fs + p * (fe - fs)), len(p))
                for r, (fs, fe), p in zip(ROLES, self.ranges, phases)
                if r in self.walks
            }
            out = [out.get(r, out["flat"]) for r in ROLES]
            self.sampled[key] = np.array([o[0] for o in out]), np.array([o[1] for o in out])
        samples, has = self.sampled[key]
        return samples.copy(), has.copy()

    def contact_points(self, pose, layout=None):
        """(F, 4, 3) heel and toe points of poses (in `layout`, the job's own by default), in the upright
        frame (armature origin at 0)."""
        mats = armature_matrices(self.rig, layout or self.layout, pose, [b for b, _ in self.contacts.values()])
        pts = np.stack([bone_point(self.rig, mats, *self.contacts[r]) for r in CONTACT_ROLES], 1)
        return times(pts, self.upright.T), mats

    def balls(self, mats):
        """(F, 2, 3) each foot's ball, in the upright frame, the joint where GMD measures a foot's
        skating: the head of its toe bone (the foot's child on the way to the toe point), or the toe
        point itself where that is on the foot bone."""
        out = []
        for role, (_, toe) in zip(("left_toe", "right_toe"), feet_and_toes(self.rig, self.contacts)):
            out.append(bone_point(self.rig, mats, *((toe, "head") if toe is not None else self.contacts[role])))
        return times(np.stack(out, 1), self.upright.T)

    def heel_corners(self):
        """Per foot, (bone, end) of its heel's other corner where it has one (soles.heel_corners), else None."""
        return heel_corners(self.rig, self.contacts, np.linalg.solve(self.upright, [0.0, 0.0, 1.0]))

    def sole_rest(self, mats):
        """(F, k, 3) the points of the soles beyond heel and toe, in the upright frame: the balls
        (job.balls, first, in foot order) and the heels' other corners where the rig has them."""
        corners = [times(bone_point(self.rig, mats, *c)[:, None], self.upright.T) for c in self.heel_corners() if c]
        return np.concatenate([self.balls(mats), *corners], axis=1)


def prepare(armature, terrain, path, walks, settings=None, scene=None):
    """Check the inputs and read them from Blender."""
    settings = settings or Settings()
    scene = scene or bpy.context.scene
    warnings = []
    read.check_object(armature, "ARMATURE", "armature")
    if armature.parent is not None:
        raise WalkerError(f"armature '{armature.name}' is parented to '{armature.parent.name}'; clear its parent first")
    if armature.library is not None:  # Blender keeps none of a linked object's changes: its Action is its library's
        raise WalkerError(
            f"armature '{armature.name}' is linked from library '{armature.library.filepath}', so it cannot "
            "be given a new Action; make a library override (Object > Library Override > Make) or make it "
            "local (Object > Relations > Make Local)"
        )
    read.check_rig_object(armature)
    drive = driven.find_drive(armature)
    if drive is None:
        read.check_not_generated(armature)
    walks = names.check_roles(walks)
    _check_settings(settings)
    tilt = _tilt(armature, settings.forward_axis)
    upright = upright_of(armature, tilt)
    curves, keys = _walk_curves(armature, walks, warnings)
    ranges = _ranges(walks, curves, keys)
    if drive is None:
        rig, samplers, keyed, drives = read.rig(armature), {}, {(b, p) for c in curves.values() for b, p, _ in c}, None
    else:
        rig, samplers, keyed, drives = drive_walks(armature, drive, walks, curves, ranges)
    root = _root_bone(armature, rig) if settings.root_motion == "bone" and drive is None else None
    preset, points = find_contacts(armature, rig, settings.contacts, curves["flat"], ranges[0], upright)
    if drive is None:  # a driven rig's skeleton is plain: Blender's own posing stands in for its constraints
        read.check_chain(armature, rig, [rig.index(bone) for bone, _ in points.values()])
    contacts = {r: (rig.index(b), end) for r, (b, end) in points.items()}
    _check_real_points(rig, contacts)
    legs, layout = _legs_and_layout(armature, settings, rig, contacts, keyed, warnings)
    depsgraph = read.depsgraph()
    route = read.route(path, depsgraph, warnings)
    job = Job(
        armature=armature,
        walks=walks,
        settings=settings,
        rig=rig,
        preset=preset,
        contacts=contacts,
        curves=curves,
        keys=keys,
        layout=layout,
        legs=legs,
        ranges=ranges,
        tilt=tilt,
        upright=upright,
        terrain=terrain,
        ground=None,
        route=route,
        fps=scene.render.fps / scene.render.fps_base,
        f0=scene.frame_start if settings.frame_start is None else settings.frame_start,
        warnings=warnings,
        root=root,
        driven=drives,
        samplers=samplers,
    )
    _derive_soles(job)
    job.ground = read.ground(terrain, depsgraph, route, _reach(job) + CORRIDOR_MARGIN)
    return job


def _reach(job):
    """How far from the armature's origin (so from the path, which carries it) any contact point gets
    in the walks, in world metres: at most the chain bound (_chain_reach), however the leg IK turns
    the bones; the margin past it (CORRIDOR_MARGIN) covers where full mode moves the feet from the
    walks' poses. The footprint and the checks (the cliffs, the held holes) sample the path itself, so
    they need no more."""
    samples, _ = job.sample(gait.stride_grid(job.cycle))
    points, _ = job.contact_points(samples.reshape(-1, samples.shape[-1]))
    walked = float(np.linalg.norm(points[..., :2], axis=-1).max())
    return min(walked, _chain_reach(job.rig, job.contacts) * float(np.linalg.norm(job.upright, 2)))


def _chain_reach(rig, contacts):
    """The farthest from the armature's origin any contact point can get in any pose, in armature
    units: along each point's chain from the origin, every bone's length and its rest gap from its
    parent's tail (the origin, for the root), plus the point's offset."""
    heads, axes = rig.rest[:, :3, 3], rig.rest[:, :3, 1]
    tails = heads + axes * rig.lengths[:, None]
    far = 0.0
    for bone, end in contacts.values():
        chain = rig.chain([bone])
        start = np.array([tails[rig.parents[b]] if rig.parents[b] >= 0 else np.zeros(3) for b in chain])
        offset = 0.0 if isinstance(end, str) else float(np.linalg.norm(end))
        far = max(far, float(np.linalg.norm(heads[chain] - start, axis=1).sum() + rig.lengths[chain].sum()) + offset)
    return far


def _root_bone(armature, rig):
    """The one top-level bone, which --root-motion bone keys the travel on: every other bone moves with it."""
    tops = [name for name, parent in zip(rig.names, rig.parents) if parent < 0]
    if len(tops) != 1:
        raise WalkerError(
            f"armature '{armature.name}' has {len(tops)} top-level bones ({', '.join(tops)}), and "
            f"--root-motion bone keys the travel on the one bone all others hang from; parent them to a single "
            f"root bone, or pass --root-motion object"
        )
    return rig.index(tops[0])


def upright_of(armature, tilt):
    """Armature space into the world's orientation at heading 0: its tilt (_tilt) and scale."""
    return tilt @ np.diag(np.array(armature.matrix_basis.to_scale()))


def find_contacts(armature, rig, given, curves, frame_range, upright):
    """(where the heel and toe points came from, {role: (bone, end)}): the `given` points, else the first
    preset's whose names the rig has, else those on the legs found from the hierarchy and the motion of
    `curves` (a walk's or a take's F-curves) over `frame_range`."""
    if given or names.match_rig(rig.names) is not None:
        return names.resolve_contacts(rig.names, given)
    return _hierarchy_contacts(armature, rig, curves, frame_range, upright)


def walk_contacts(armature, flat, forward_axis):
    """find_contacts for a rig and its flat walk alone (the panel's Detect Heel and Toe)."""
    curves, _ = read.walk_curves(flat, armature, "flat")
    read.check_keys(flat, "flat", curves)
    rig, upright = read.rig(armature), upright_of(armature, _tilt(armature, forward_axis))
    return find_contacts(armature, rig, None, curves, tuple(flat.frame_range), upright)


def _hierarchy_contacts(armature, rig, curves, frame_range, upright):
    """(the legs found as the report says them, {role: (bone, SOLE)}) of a rig whose names no preset
    knows: its two legs found from the hierarchy and the flat walk (core/feet/hierarchy.py), the heel
    on each foot bone and the toe on its toe bone (the foot bone where it has none, and a real tail)."""
    up, left = (unit(np.linalg.solve(upright, axis)) for axis in np.eye(3)[[2, 1]])
    legs = find_chains(rig, _cycle_matrices(rig, curves, frame_range), up, left)
    found = "; ".join(chain_text(rig, leg) for leg in legs) or "none"
    if len(legs) != 2:
        raise WalkerError(
            f"armature '{armature.name}': cannot find heel and toe bones by name, nor two legs in its "
            f"hierarchy (chains of three or more bones down to its lowest moving leaves; found "
            f"{len(legs)}: {found}); pass --contacts left_heel=BONE:sole,left_toe=BONE:sole,"
            f"right_heel=BONE:sole,right_toe=BONE:sole with each foot's ankle bone and toe bone"
        )
    points = {}
    for side, leg in zip(("left", "right"), legs):
        if leg.toe is None and invented_tail(rig, leg.foot):
            raise WalkerError(
                f"armature '{armature.name}': the {side} leg ends at its foot '{rig.names[leg.foot]}', which has "
                f"no toe bone and a tail the importer made up (a zero-length BVH End Site), so nothing shows "
                f"where its sole and toes are; pass --contacts with its heel and toe as offsets on it "
                f"({rig.names[leg.foot]}:X/Y/Z)"
            )
        toe = leg.foot if leg.toe is None else leg.toe
        points |= {f"{side}_heel": (rig.names[leg.foot], names.SOLE), f"{side}_toe": (rig.names[toe], names.SOLE)}
    text = ", ".join(f"{side} leg {chain_text(rig, leg)}" for side, leg in zip(("left", "right"), legs))
    return f"{names.HIERARCHY}: {text}", points


def _cycle_matrices(rig, curves, frame_range):
    """(n, B, 4, 4) every bone's armature-space pose matrix over the frames (first, last) of a walk's
    cycle or a take, about a frame apart."""
    layout = channel_layout(rig, {(b, p) for b, p, _ in curves})
    fs, fe = frame_range
    times = fs + gait.stride_grid(fe - fs) * (fe - fs)
    pose, _ = layout.assemble(read.CurveSampler(curves)(times), len(times))
    mats = armature_matrices(rig, layout, pose, range(len(rig.names)))
    return np.stack([mats[b] for b in range(len(rig.names))], 1)


def _check_real_points(rig, contacts):
    """Refuse a contact point an importer made up: Walker would plant a point the foot never has."""
    for role, (b, end) in contacts.items():
        if end == "tail" and invented_tail(rig, b):
            raise WalkerError(
                f"contact {role}='{rig.names[b]}:tail' is a point the importer made up (the tail of an end "
                f"bone, or of a zero-length BVH End Site, which Blender makes as long as its parent); pass "
                f"{rig.names[b]}:sole for the point on the ground under it, or a point of another bone"
            )


def _derive_soles(job):
    """Make each SOLE contact an offset on its bone: the point on the flat walk's ground under the
    ankle (a heel) or the foot's front (a toe), found from the walk's stance (core/feet/soles.py)."""
    roles = [r for r, (_, end) in job.contacts.items() if end == names.SOLE]
    if not roles:
        return
    rig = job.rig
    feet = [(foot, toe if toe is not None else foot) for foot, toe in feet_and_toes(rig, job.contacts)]
    if min(min(pair) for pair in feet) < 0:
        raise WalkerError(
            f"armature '{job.armature.name}': the heel and toe points ({', '.join(roles)}) share no foot bone; "
            "pass --contacts with a heel and a toe point on each foot"
        )
    samples, _ = job.sample(gait.stride_grid(job.cycle))
    mats = armature_matrices(rig, job.layout, samples[0], [b for pair in feet for b in pair])
    foot_mats = np.stack([mats[f] for f, _ in feet], 1)
    toe_mats = np.stack([mats[t] for _, t in feet], 1)
    fronts = [bone_point(rig, mats, t, "head" if invented_tail(rig, t) else "tail") for _, t in feet]
    joints = np.stack([foot_mats[..., :3, 3], toe_mats[..., :3, 3], np.stack(fronts, 1)], 2)
    up, forward = job.upright.T @ np.array([0.0, 0.0, 1.0]), job.upright.T @ np.array([1.0, 0.0, 0.0])
    heel, toe = soles(foot_mats, toe_mats, joints, up, forward)
    found = {"left_heel": (feet[0][0], heel[0]), "left_toe": (feet[0][1], toe[0])}
    found |= {"right_heel": (feet[1][0], heel[1]), "right_toe": (feet[1][1], toe[1])}
    for role in roles:
        bone, offset = found[role]
        if not np.all(np.isfinite(offset)):
            raise WalkerError(
                f"walk '{job.walks['flat'].name}' never rests the {role.split('_')[0]} foot on the ground, so "
                f"Walker cannot find its sole; pass --contacts with heel and toe points on the ground"
            )
        job.contacts[role] = (bone, tuple(float(v) for v in offset))


def _check_settings(settings):
    first, _ = read.playable_frames()
    if settings.frame_start is not None and settings.frame_start < first:
        raise WalkerError(
            f"--frame-start {settings.frame_start} is before Blender's first frame {first}; "
            f"give a --frame-start of {first} or later"
        )
    if settings.simplify is not None and not (settings.simplify > 0 and math.isfinite(settings.simplify)):
        raise WalkerError(f"--simplify {settings.simplify} must be a positive tolerance")
    allowed = settings.allow_ground_error
    if allowed is not None and not (allowed > 0 and math.isfinite(allowed)):
        raise WalkerError(f"--allow-ground-error {allowed} must be a positive number of millimetres")
    if settings.holes not in HOLES:
        raise WalkerError(f"--holes {settings.holes!r} must be one of {', '.join(HOLES)}")
    if settings.verify not in VERIFY:
        raise WalkerError(f"--verify {settings.verify!r} must be one of {', '.join(VERIFY)}")
    if not (settings.swing_clearance >= 0 and math.isfinite(settings.swing_clearance)):
        raise WalkerError(
            f"--swing-clearance {settings.swing_clearance} must be a positive number of metres, or 0 to switch it off"
        )
    if settings.root_motion not in ROOT_MOTION:
        raise WalkerError(f"--root-motion {settings.root_motion!r} must be one of {', '.join(ROOT_MOTION)}")
    if settings.speed is not None and not (settings.speed > 0 and math.isfinite(settings.speed)):
        raise WalkerError(f"--speed {settings.speed} must be a positive number of metres per second")


def _walk_curves(armature, walks, warnings):
    """(role -> the walk's {(bone, prop, index): F-curve}, role -> their keys as read.check_keys read
    them), warning of bones the armature lacks."""
    curves, keys = {}, {}
    for role in walks:
        curves[role], foreign = read.walk_curves(walks[role], armature, role)
        keys[role] = read.check_keys(walks[role], role, curves[role])
        if foreign:
            warnings.append(
                f"Action '{walks[role].name}' keys bones armature '{armature.name}' lacks, "
                f"ignored: {', '.join(foreign)}"
            )
    return curves, keys


def _legs_and_layout(armature, settings, rig, contacts, keyed, warnings):
    """(per foot its Leg, or [None, None] without two; the pose's channel Layout): the `keyed` (bone,
    prop) groups, and the leg bones' rotations the IK writes, playing their current pose elsewhere."""
    keyed = set(keyed)
    legs, fill = [None, None], {}
    if settings.plants():
        legs = find_legs(rig, contacts)
        for side, leg in zip(("left", "right"), legs):
            if leg is None:
                warnings.append(
                    f"armature '{armature.name}' has no thigh and shin above the {side} foot's "
                    f"heel and toe bones: leg IK, foot locking and alignment are off"
                )
    legs = legs if None not in legs else [None, None]
    for b in [b for leg in legs if leg for b in (leg.thigh, leg.shin, leg.foot, leg.toe) if b is not None]:
        group = (rig.names[b], rotation_prop(rig.modes[b]))
        if group not in keyed:
            keyed.add(group)
            fill[group] = rig.current[group[1]][b]
    return legs, channel_layout(rig, keyed, fill)


def over_feet(rig, contact):
    """The bones over every (bone, end) contact point's bone: the root, the pelvis and what lies between."""
    return set.intersection(*[set(rig.chain([b])) for b, _ in contact])


def travel_root(rig, contact, keyed):
    """The bone that carries a walk's or a take's travel: the topmost over both feet's contact points
    whose location is among the `keyed` (bone name, prop) groups, or None."""
    return next((b for b in sorted(over_feet(rig, contact)) if (rig.names[b], "location") in keyed), None)


def channel_layout(rig, groups, fill=None):
    """The Layout of (bone, prop) groups in the rig's bone order, each bone's in PROPS order."""
    return Layout(sorted(groups, key=lambda g: (rig.index(g[0]), PROPS.index(g[1]))), fill)


def _ranges(walks, curves, keys):
    """Each walk's (frame_start, frame_end), in ROLES order, a walk left out taking the flat walk's: the
    cycle Blender's NLA plays (a Manual Frame Range picks it out of a longer take). Refused: one of one
    frame or less or of more than MAX_CYCLE, and one reaching past the walk's keys, where it would hold
    a pose."""
    ranges = {r: tuple(action.frame_range) for r, action in walks.items()}
    for role, (fs, fe) in ranges.items():
        walk = f"Action '{walks[role].name}' ({role} walk)"
        if fe - fs < 1:
            raise WalkerError(f"{walk} spans {fe - fs:g} frames; a cycle needs more than one")
        if fe - fs > MAX_CYCLE:
            raise WalkerError(
                f"{walk} spans {fe - fs:,g} frames, and Walker takes a walk cycle of at most {MAX_CYCLE:,} "
                f"frames; set its Manual Frame Range to one cycle or pick another Action"
            )
        span = read.key_span(curves[role], keys[role])
        if span is not None and (fs < span[0] - read.KEY_GAP or fe > span[1] + read.KEY_GAP):
            raise WalkerError(
                f"{walk} plays frames {fs:g}-{fe:g} but its channels are keyed over {span[0]:g}-{span[1]:g}, "
                f"so it would hold a pose for part of each cycle; set its Manual Frame Range to the walk "
                f"cycle, within its keys"
            )
    return [ranges.get(r, ranges["flat"]) for r in ROLES]


def _tilt(ob, axis):
    """The object's rotation with its heading taken out: `axis` (its local facing) turned onto +X.

    What is left is only its tilt (say, a Y-up import rotated upright), so a bake starts from the
    same pose whatever heading the object has, a previous bake's included.
    """
    if axis not in AXES:
        raise WalkerError(f"--forward-axis {axis!r} must be one of {', '.join(AXES)}")
    rot = np.array(ob.matrix_basis.to_quaternion().to_matrix())
    f = rot @ np.array(AXES[axis], dtype=float)
    if math.hypot(f[0], f[1]) < 1e-3:
        raise WalkerError(
            f"armature '{ob.name}': its forward axis {axis} points straight up or down; "
            f"pass the --forward-axis its character faces"
        )
    psi = math.atan2(f[1], f[0])
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ rot
