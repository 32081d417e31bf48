"""The one bake: read -> course -> weights -> pose -> contact -> write."""

import math
import time
from dataclasses import dataclass, field

import bpy
import numpy as np
from mathutils import Euler

from .blender import read, write
from .core import course, gait, holes, names, plant, quality, simplify
from .core.contact import CONTACT_ROLES, ground_offsets
from .core.errors import WalkerError, frame_ranges
from .core.fk import armature_matrices, bone_point
from .core.ik import rotation_about_z
from .core.ik import unit as feet_unit
from .core.pose import PROPS, ROLES, Layout, blend_pose_at
from .core.report import build_report
from .core.rotations import matrix_to_euler, matrix_to_quat, quat_multiply, quat_to_axis_angle, quat_to_matrix
from .core.slopes import weights

AXES = {"X": (1, 0, 0), "-X": (-1, 0, 0), "Y": (0, 1, 0), "-Y": (0, -1, 0), "Z": (0, 0, 1), "-Z": (0, 0, -1)}
MAX_FRAMES = 1_000_000  # a bake of this many frames or more is refused
HOLES = ("error", "hold")  # what a bake does over a hole in the terrain under the path
CLIFF_SLOPE = math.tan(math.radians(80))  # ground rising or falling steeper than this is a cliff
CYCLIC_TOLERANCE = 1e-3  # a walk's last frame may differ from its first by this (metres, radians)
LENGTH_RATIO = 1.25  # walks whose cycle lengths differ by more than this factor are warned of
PHASE_TOLERANCE = 0.1  # of a cycle: walks whose feet land further apart than this are warned of


@dataclass
class Settings:
    frame_start: int | None = None   # default: the scene's start
    frame_end: int | None = None     # default: where the walker reaches the end of the path
    speed: float | None = None       # m/s; default: stride-matched
    forward_axis: str = "-Y"         # the armature's local axis its character faces
    contacts: dict | None = None     # {role: "BONE:head|tail"}; default: found from bone names
    action_name: str | None = None   # default: "<armature>_walk"
    replace: bool = False
    paper: bool = False              # the paper's method only: switches off everything below
    foot_ik: bool = True             # plant the feet by two-bone leg IK
    foot_align: bool = True          # pitch and roll planted feet to the surface
    foot_lock: bool = True           # keep planted feet fixed in the world for their stance
    smoothing: bool = True           # slopes from the footprint, not one point
    smoothing_window: float | None = None  # metres along the path; default: the flat walk's stride
    simplify: float | None = None    # fewer keys, each curve within this of the dense bake; None: every frame
    holes: str = "error"             # no ground under the path: "error", or "hold" the last ground over it

    def uses(self, feature):
        """Whether a feature beyond the paper is on: its own switch, unless paper mode is."""
        return not self.paper and getattr(self, feature)


@dataclass
class Result:
    action: object
    report: dict
    warnings: list = field(default_factory=list)


@dataclass
class Job:
    """One bake's inputs, checked and read into arrays."""

    armature: object
    walks: dict
    settings: Settings
    rig: object
    preset: str
    contacts: dict        # role -> (bone index, "head" | "tail")
    curves: dict          # role -> {(bone, prop, index): F-curve}
    layout: Layout
    ranges: list          # each walk's (frame_start, frame_end), in ROLES order
    tilt: np.ndarray      # the object's rotation without its heading
    upright: np.ndarray   # tilt and scale: armature space into the world's orientation at heading 0
    legs: list            # per foot, its thigh, shin and foot bones for leg IK (None: none found)
    ground: object
    route: object
    fps: float
    f0: int
    warnings: list

    @property
    def cycle(self):
        return self.ranges[0][1] - self.ranges[0][0]

    def sample(self, phase):
        """(5, n, width) walk samples at the given phases and the (5, width) keyed masks."""
        out = [self.layout.assemble(read.sample_curves(self.curves[r], fs + phase * (fe - fs)), len(phase))
               for r, (fs, fe) in zip(ROLES, self.ranges)]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    def contact_points(self, pose):
        """(F, 4, 3) heel and toe points of poses, in the upright frame (armature origin at 0)."""
        mats = armature_matrices(self.rig, self.layout, pose, [b for b, _ in self.contacts.values()])
        pts = np.stack([bone_point(self.rig, mats, *self.contacts[r]) for r in CONTACT_ROLES], 1)
        return pts @ self.upright.T, mats


def prepare(armature, terrain, path, walks, settings=None, scene=None):
    """Check the inputs and read them from Blender."""
    settings = settings or Settings()
    scene = scene or bpy.context.scene
    warnings = []
    read.check_object(armature, "ARMATURE", "armature")
    if armature.parent is not None:
        raise WalkerError(f"armature '{armature.name}' is parented to '{armature.parent.name}'; clear its parent first")
    names.check_roles(walks, "Action")
    if settings.simplify is not None and not (settings.simplify > 0 and math.isfinite(settings.simplify)):
        raise WalkerError(f"--simplify {settings.simplify} must be a positive tolerance")
    if settings.holes not in HOLES:
        raise WalkerError(f"--holes {settings.holes!r} must be one of {', '.join(HOLES)}")
    if settings.speed is not None and not (settings.speed > 0 and math.isfinite(settings.speed)):
        raise WalkerError(f"--speed {settings.speed} must be a positive number of metres per second")
    tilt = _tilt(armature, settings.forward_axis)

    rig = read.rig(armature)
    preset, points = names.resolve_contacts(rig.names, settings.contacts)
    read.check_chain(armature, rig, [rig.index(bone) for bone, _ in points.values()])
    curves = {}
    for role in ROLES:
        curves[role], foreign = read.walk_curves(walks[role], armature, role)
        if foreign:
            warnings.append(f"Action '{walks[role].name}' keys bones armature '{armature.name}' lacks, "
                            f"ignored: {', '.join(foreign)}")
    keyed = {(b, p) for c in curves.values() for b, p, _ in c}
    contacts = {r: (rig.index(b), end) for r, (b, end) in points.items()}
    legs, fill = [None, None], {}
    if any(settings.uses(f) for f in ("foot_ik", "foot_align", "foot_lock")):
        legs = plant.find_legs(rig, contacts)
        for side, leg in zip(("left", "right"), legs):
            if leg is None:
                warnings.append(f"armature '{armature.name}' has no thigh and shin above the {side} foot's "
                                f"heel and toe bones: leg IK, foot locking and alignment are off")
        for b in ([] if None in legs else [b for leg in legs for b in (leg.thigh, leg.shin, leg.foot)]):
            group = (rig.names[b], plant.rotation_prop(rig.modes[b]))
            if group not in keyed:  # IK writes it: give it channels, playing its current pose elsewhere
                keyed.add(group)
                fill[group] = rig.current[group[1]][b]
    layout = Layout(sorted(keyed, key=lambda g: (rig.index(g[0]), PROPS.index(g[1]))), fill)
    ranges = [tuple(walks[r].frame_range) for r in ROLES]
    for role, (fs, fe) in zip(ROLES, ranges):
        if fe - fs < 1:
            raise WalkerError(f"Action '{walks[role].name}' ({role} walk) spans {fe - fs:g} frames; "
                              f"a cycle needs more than one")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return Job(
        armature=armature, walks=walks, settings=settings, rig=rig, preset=preset,
        contacts=contacts, curves=curves, layout=layout, legs=legs if None not in legs else [None, None],
        ranges=ranges, tilt=tilt, upright=tilt @ np.diag(np.array(armature.matrix_basis.to_scale())),
        ground=read.ground(terrain, depsgraph), route=read.route(path, depsgraph, warnings),
        fps=scene.render.fps / scene.render.fps_base,
        f0=scene.frame_start if settings.frame_start is None else settings.frame_start, warnings=warnings)


def strides(job):
    """Each walk's stride in metres per cycle, and the root drift to take out of walks not in place."""
    grid = gait.stride_grid(job.cycle)
    samples, _ = job.sample(grid)
    # Root motion is carried by the topmost bone over both feet whose location is keyed.
    chains = [set(job.rig.chain([b])) for b, _ in job.contacts.values()]
    carriers = [b for b in sorted(set.intersection(*chains)) if (job.rig.names[b], "location") in job.layout.slices]
    root = carriers[0] if carriers else None
    root_loc = job.layout.slices.get((job.rig.names[root], "location")) if root is not None else None
    values, drift, planted = [], np.zeros((5, job.layout.width)), []
    for k, role in enumerate(ROLES):
        pts, mats = job.contact_points(samples[k])
        root_head = None if root is None else mats[root][:, :3, 3] @ job.upright.T
        value, moves = gait.stride(grid, pts, root_head, np.array([1.0, 0.0, 0.0]))
        planted.append(gait.planted(grid, pts, np.array([1.0, 0.0, 0.0]), value if moves else 0.0, value,
                                    gait.WALK_NORMALS[k]))
        if value is None and job.settings.speed is None:
            raise WalkerError(
                f"walk '{job.walks[role].name}': its stance foot does not travel backward and its root does "
                f"not move forward, so no stride can be derived; give --speed M/S or check --forward-axis")
        values.append(value)
        if moves:
            drift[k, root_loc] = samples[k][-1, root_loc] - samples[k][0, root_loc]
    return values, drift, np.array(planted).transpose(1, 0, 2, 3)  # (planted, flat, height; walk, phase, foot)


def plan(job, stride_values):
    """The course on every frame: arc length, position, heading, ground, θ, φ and the weights."""
    settings = job.settings
    n_max = None
    if settings.frame_end is not None:
        if settings.frame_end < job.f0:
            raise WalkerError(f"the frame range {job.f0}-{settings.frame_end} is empty or reversed; "
                              f"give an end after the start")
        n_max = settings.frame_end - job.f0 + 1
    step = settings.speed / job.fps if settings.speed else None
    smooth = settings.uses("smoothing")
    window = settings.smoothing_window or stride_values[0] or 1.0
    if window <= 0 or not math.isfinite(window):
        raise WalkerError(f"--smoothing-window {window} must be a positive number of metres")
    fewest = job.route.length / (step if step else max(stride_values) / job.cycle)  # frames the path takes
    if fewest >= MAX_FRAMES and (n_max is None or n_max >= MAX_FRAMES):  # refused before it is sampled
        raise _too_long()
    reach = None  # how far the walker can get in n_max frames: the grid need not go further
    if n_max is not None:
        reach = (n_max * step if step else n_max * max(stride_values) / job.cycle) + 2 * course.GRID
        reach += window if smooth else 0.0  # the footprints at the grid's end and at the last frame's
    grid = course.along(job.route, job.ground, reach) if step is None or smooth else None
    if smooth:
        _smooth(grid, course.footprint_slopes(grid, grid["s"], grid["heading"], window))
    s = course.arc_lengths(job.route, grid, stride_values, job.cycle, step, min(n_max or MAX_FRAMES + 1,
                                                                                  MAX_FRAMES + 1))
    if len(s) >= MAX_FRAMES:
        raise _too_long()
    last, limit = job.f0 + len(s) - 1, bpy.types.Scene.bl_rna.properties["frame_current"].hard_max
    if last > limit:
        raise WalkerError(f"the bake would key frames {job.f0}-{last}, past Blender's last frame {limit}; "
                          f"give an earlier --frame-start or an earlier --frame-end")
    if n_max is not None and len(s) < n_max:
        job.warnings.append(f"the walker reaches the end of path '{job.route.name}' at frame "
                            f"{job.f0 + len(s) - 1}, before frame {settings.frame_end}")
    c = course.sample(job.route, job.ground, s)
    c["s"], c["frames"], c["grid"] = s, job.f0 + np.arange(len(s)), grid
    if smooth:
        _smooth(c, course.footprint_slopes(grid, s, c["heading"], window))
    steep = np.degrees(np.maximum(np.abs(c["theta"]), np.abs(c["phi"]))) > 45
    if steep.any():
        job.warnings.append(f"slopes past 45° at frames {frame_ranges(c['frames'][steep])}: "
                            f"the weights are clamped to 1")
    return c


def _too_long():
    return WalkerError(f"the bake would run {MAX_FRAMES:,} frames or more, and Walker bakes at most "
                       f"{MAX_FRAMES - 1:,}; give a shorter path, a faster --speed or an earlier --frame-end")


def _smooth(c, slopes_):
    """Put footprint slopes and their weights in place of the point ones."""
    c["theta"], c["phi"] = slopes_
    c["w_fb"], c["w_lr"] = weights(*slopes_)


def bake(armature, terrain, path, walks, settings=None, scene=None, progress=None):
    """Bake `armature` walking along `path` over `terrain`; `walks` maps ROLES to Actions.

    `progress(fraction, text)`, if given, hears of each stage as it starts.
    """
    t0 = time.perf_counter()
    progress = progress or (lambda fraction, text: None)
    progress(0.0, "Reading the rig, walks, terrain and path")
    settings = settings or Settings()
    out_name = settings.action_name or f"{armature.name}_walk"
    write.check_action_name(out_name, settings.replace, set(walks.values()))
    job = prepare(armature, terrain, path, walks, settings, scene)
    progress(0.2, "Sampling the course")
    stride_values, drift, planted_grid = strides(job)
    job.warnings += walk_warnings(job, drift)
    if settings.holes == "hold":
        job.ground = holes.HeldGround(job.ground, course.along(job.route, job.ground), job.route.name)
    c = plan(job, stride_values)
    frames, n = c["frames"], len(c["frames"])
    if not c["hit"].all():
        raise WalkerError(f"terrain '{job.ground.name}' has no ground under path '{job.route.name}' at frames "
                          f"{frame_ranges(frames[~c['hit']])}; fill the holes, keep the path over the terrain, "
                          f"or pass --holes hold to walk on over them")
    if settings.holes == "hold" and job.ground.holes(c["pos"]).any():
        job.warnings.append(f"terrain '{job.ground.name}' has no ground under path '{job.route.name}' at frames "
                            f"{frame_ranges(frames[job.ground.holes(c['pos'])])}: the walker holds the last "
                            f"ground before them (--holes hold)")
    _check_cliffs(job, c)

    # The pose: every walk sampled once per distinct phase, blended per frame.
    progress(0.4, f"Blending {n} frames")
    phase_u, phase_idx = np.unique(np.round(gait.phases(n, job.cycle), 9), return_inverse=True)
    samples, has = job.sample(phase_u)
    samples -= phase_u[None, :, None] * drift[:, None, :]
    pose = blend_pose_at(samples, phase_idx, has, job.layout, c["w_fb"], c["w_lr"], c["theta"] >= 0, c["phi"] >= 0)

    # Grounding: contact points in the world with the body at height 0, then the offset that lands them.
    progress(0.6, "Grounding the feet")
    yaw = np.unwrap(np.arctan2(c["heading"][:, 1], c["heading"][:, 0]))
    pos = c["pos"]
    body_rot = rotation_about_z(yaw) @ job.upright
    up_pts, mats = job.contact_points(pose)
    world = _world(up_pts, yaw, pos)
    ground_z = _ground_under(job, world, frames)
    offset, support = ground_offsets(world, ground_z)
    pelvis = _pelvis(job)
    at = np.round(gait.phases(n, job.cycle) * (planted_grid.shape[2] - 1)).astype(int)
    planted, flat, height = (gait.blend_scalar(list(g[:, at]), c["w_fb"][:, None], c["w_lr"][:, None],
                                               (c["theta"] >= 0)[:, None], (c["phi"] >= 0)[:, None])
                             for g in planted_grid)  # each walk's contact phases, blended as its pose is
    planted, flat = planted > 0.5, flat > 0.5
    paper_pts = world + np.array([0, 0, 1.0]) * offset[:, None, None]
    figures = {"paper": quality.figures(paper_pts, ground_z, planted, job.fps,
                                        (mats[pelvis][:, :3, 3] @ job.upright.T)[:, 2] + offset,
                                        np.zeros((n, 2), dtype=bool))}
    final, held = paper_pts, None  # where Walker puts the contact points, and the feet it plants
    if job.legs[0] is not None:
        normal = np.stack([gait.blend_scalar(gait.WALK_NORMALS[:, k], c["w_fb"], c["w_lr"], c["theta"] >= 0,
                                             c["phi"] >= 0) for k in range(3)], axis=1)
        pose, offset, hyper = plant.plant(
            rig=job.rig, layout=job.layout, pose=pose, legs=job.legs,
            contact_bones=[b for b, _ in job.contacts.values()], points0=world, ground=job.ground,
            planted=planted, flat=flat, clearance=height, body_rot=body_rot, position=pos,
            normal_assumed=feet_unit(np.einsum("fij,fj->fi", rotation_about_z(yaw), normal)),
            uses=settings.uses, fps=job.fps)
        up_pts, mats = job.contact_points(pose)
        world = _world(up_pts, yaw, pos) + np.array([0, 0, 1.0]) * offset[:, None, None]
        ground_z = _ground_under(job, world, frames)
        support = np.argmin(world[..., 2] - ground_z, axis=1)
        final, held = world, planted
        figures["full"] = quality.figures(world, ground_z, planted, job.fps,
                                          (mats[pelvis][:, :3, 3] @ job.upright.T)[:, 2] + offset, hyper)

    # Output: the route and heading on the object, every keyed pose channel, one key per frame.
    progress(0.8, "Writing the Action")
    location = np.column_stack([pos, offset]) - np.array(armature.delta_location)
    rot_path, rotation = _object_rotation(armature, job.tilt, yaw)
    channels = [("location", i, "Object Transforms", location[:, i]) for i in range(3)]
    channels += [(rot_path, i, "Object Transforms", rotation[:, i]) for i in range(rotation.shape[1])]
    for bone, prop in job.layout.groups:
        sl = job.layout.slices[(bone, prop)]
        data_path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'
        channels += [(data_path, i, bone, pose[:, sl.start + i]) for i in range(sl.stop - sl.start)]
    simplified = None
    if settings.simplify is not None:  # each curve's own key frames, within the tolerance of the dense bake
        dense = np.column_stack([ch[3] for ch in channels])
        keys = simplify.reduce(frames, dense, settings.simplify)
        simplified = {"tolerance": settings.simplify, "dense_keys": dense.size,
                      "keys": int(sum(len(kf) for kf, _ in keys)),
                      "max_error": float(simplify.max_error(frames, dense, keys).max())}
        del dense
        channels = [(path_, i, group, kv, kf) for (path_, i, group, _), (kf, kv) in zip(channels, keys)]
    checked = []

    def check():  # with the Action assigned, before it takes its name: an interruption here leaves none
        progress(0.9, "Checking the grounding as Blender plays the bake")
        checked.extend(_check_grounding(job, frames, final, held))

    action = write.write_bake(armature, out_name, frames, channels, set(walks.values()), check)
    check_frames, error, model = checked
    if model.max() > GROUND_TOLERANCE:
        job.warnings.append(
            f"as Blender plays the bake, a contact point is {model.max() * 1000:.1f} mm from where Walker put it "
            f"on frame {check_frames[model.argmax()]}, and the support {error.max() * 1000:.1f} mm off the "
            f"ground: the rig does something Walker's FK does not model")

    del channels, pose, mats, up_pts  # the report's rows, one dict a frame, are built without them
    report = build_report(
        frames=frames, theta=c["theta"], phi=c["phi"], w_fb=c["w_fb"], w_lr=c["w_lr"], ground=c["ground"],
        position=pos, heading=c["heading"], offset=offset, support=support, check_frames=check_frames,
        check_error=error, s=c["s"], fps=job.fps,
        strides=dict(zip(ROLES, stride_values)), seconds=time.perf_counter() - t0, casts=job.ground.casts,
        contacts_preset=job.preset, action=action.name, warnings=job.warnings, planted=planted, figures=figures)
    if simplified:
        report["summary"]["simplify"] = simplified
    return Result(action, report, job.warnings)


def analyze(terrain, path):
    """The course of `path` over `terrain` without baking: a survey dict and its lines of text."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    warnings = []
    route, ground = read.route(path, depsgraph, warnings), read.ground(terrain, depsgraph)
    survey = course.survey(route, ground)

    def spans(pairs):
        return ", ".join(f"{a:.1f}-{b:.1f} m" for a, b in pairs)

    lines = [f"Path '{path.name}': {survey['length_m']:.2f} m"]
    if survey["theta_range_deg"]:
        (t0, t1), (p0, p1) = survey["theta_range_deg"], survey["phi_range_deg"]
        lines[0] += f"; θ {t0:.1f}° to {t1:.1f}°, φ {p0:.1f}° to {p1:.1f}°"
    if survey["steep_m"]:
        lines.append(f"Steeper than 45° at {spans(survey['steep_m'])} along the path (the weights clamp there)")
    if survey["off_terrain_m"]:
        lines.append(f"Off terrain '{terrain.name}' at {spans(survey['off_terrain_m'])} along the path")
    survey["lines"] = lines + warnings
    return survey


def _world(up_pts, yaw, pos):
    """World points (F, k, 3) of upright-frame points turned by the heading and moved to the route."""
    cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack([cos * up_pts[..., 0] - sin * up_pts[..., 1] + pos[:, :1],
                     sin * up_pts[..., 0] + cos * up_pts[..., 1] + pos[:, 1:], up_pts[..., 2]], axis=-1)


def _ground_under(job, world, frames):
    """(F, k) terrain height under world points; an error names the frames with no ground there."""
    under, _, hit = job.ground.cast(world[..., :2].reshape(-1, 2))
    hit = hit.reshape(world.shape[:2])
    if not hit.all():
        raise WalkerError(f"terrain '{job.ground.name}' has no ground under the feet at frames "
                          f"{frame_ranges(frames[~hit.all(axis=1)])}; extend the terrain, keep the path inside it, "
                          f"or pass --holes hold to walk on over the gaps")
    return under[:, 2].reshape(world.shape[:2])


def walk_warnings(job, drift):
    """Warnings about base walks that blend badly: a walk whose last frame is not its first, cycle
    lengths far apart, and feet landing at phases far apart (each walk's contact frames given)."""
    out = []
    ends, has = job.sample(np.array([0.0, 1.0]))
    gap = np.abs(ends[:, 1] - ends[:, 0] - drift)
    for (_, prop), sl in job.layout.slices.items():
        if prop == "rotation_quaternion":  # q and -q are one rotation
            gap[:, sl] = np.minimum(gap[:, sl], np.abs(ends[:, 1, sl] + ends[:, 0, sl]))
    names_ = {i: f"{b} {p}[{i - sl.start}]" for (b, p), sl in job.layout.slices.items()
              for i in range(sl.start, sl.stop)}
    for k, role in enumerate(ROLES):
        worst = int(np.argmax(np.where(has[k], gap[k], 0.0)))
        if has[k, worst] and gap[k, worst] > CYCLIC_TOLERANCE:
            (fs, fe), walk = job.ranges[k], job.walks[role].name
            out.append(f"walk '{walk}' is not cyclic: its last frame {fe:g} differs from its first {fs:g} "
                       f"({names_[worst]} by {gap[k, worst]:.3g}), so the bake jumps at every cycle; "
                       f"key its last frame as its first")
    lengths = [fe - fs for fs, fe in job.ranges]
    if max(lengths) > LENGTH_RATIO * min(lengths):
        listed = ", ".join(f"'{job.walks[r].name}' {n:g}" for r, n in zip(ROLES, lengths))
        out.append(f"the walks' cycle lengths differ a lot (frames: {listed}); each plays at the flat walk's "
                   f"{lengths[0]:g} frames a cycle, the others sped up or slowed down: make them one length")
    lands = _landings(job, drift)
    for side, foot in (("left", 0), ("right", 1)):
        p0 = lands[0][foot]
        if p0 is None:
            continue
        far = [k for k in range(1, len(ROLES)) if lands[k][foot] is not None
               and abs((lands[k][foot] - p0 + 0.5) % 1.0 - 0.5) > PHASE_TOLERANCE]
        if far:
            at = [f"frame {_frame_at(job, k, lands[k][foot])} of '{job.walks[ROLES[k]].name}'" for k in [0, *far]]
            out.append(f"the walks' contact frames differ a lot: the {side} foot lands on {', '.join(at)}; "
                       f"blended out of step the feet slip: shift the cycles so the feet land together")
    return out


def _landings(job, drift):
    """Per walk, per foot, the phase at which the foot lands: where, with any root travel taken out, it
    starts its longest run of moving backward (stance); None if it never changes direction. Speed
    alone tells it, whatever ground the walk was made on."""
    grid = gait.stride_grid(job.cycle)
    samples, _ = job.sample(grid)
    samples -= grid[None, :, None] * drift[:, None, :]
    out = []
    for k in range(len(ROLES)):
        pts, _ = job.contact_points(samples[k])
        foot = pts.reshape(len(grid), 2, 2, 3).mean(axis=2)[..., 0]  # forward is +X in the upright frame
        back = np.gradient(foot, grid, axis=0)[:-1] < 0  # phase 1 is phase 0 again
        out.append([_run_start(back[:, f]) for f in range(2)])
    return [[None if i is None else i / (len(grid) - 1) for i in walk] for walk in out]


def _run_start(mask):
    """Index at which the longest circular run of True in `mask` starts; None if all or none are True."""
    if mask.all() or not mask.any():
        return None
    shift = int(np.flatnonzero(~mask)[0])  # start the count on a False, so no run wraps
    rolled = np.roll(mask, -shift)
    edges = np.flatnonzero(np.diff(np.r_[0, rolled.astype(np.int8), 0]))
    starts, ends = edges[::2], edges[1::2]
    return int((starts[np.argmax(ends - starts)] + shift) % len(mask))


def _frame_at(job, k, phase):
    fs, fe = job.ranges[k]
    return f"{fs + phase * (fe - fs):.0f}"


def _check_cliffs(job, c):
    """Refuse ground under the path that rises or falls at once: a wall, or a face whose normal is level."""
    grid = c["grid"] if c["grid"] is not None else course.along(job.route, job.ground, c["s"][-1] + course.GRID)
    s, z, hit = grid["s"], grid["ground"][:, 2], grid["hit"]
    if isinstance(job.ground, holes.HeldGround):  # only the terrain's own ground: holds are warned of
        hit = hit & ~job.ground.holes(grid["pos"])
    inside = s <= c["s"][-1] + course.GRID
    both = hit[:-1] & hit[1:] & inside[1:]
    rise = np.where(both, np.diff(np.where(hit, z, 0.0)), 0.0)
    steep = np.abs(rise) > CLIFF_SLOPE * np.diff(s)
    level = hit & inside & (np.abs(np.where(hit, grid["normal"][:, 2], 1.0)) < math.cos(math.radians(80)))
    spots = np.flatnonzero(steep | level[1:] | level[:-1])
    if not len(spots):
        return
    i = spots[0]
    frames = c["frames"][(c["s"] >= s[i] - course.GRID) & (c["s"] <= s[i + 1] + course.GRID)]
    if not len(frames):
        frames = c["frames"][[int(np.argmin(np.abs(c["s"] - s[i])))]]
    rises = f"rises {rise[i]:.2f} m" if rise[i] > 0 else f"drops {-rise[i]:.2f} m"
    how = f"the ground {rises} within {s[i + 1] - s[i]:.2f} m" if steep[i] else "the ground's normal is level"
    raise WalkerError(f"terrain '{job.ground.name}' has a vertical cliff under path '{job.route.name}' "
                      f"{s[i]:.2f} m along it, at frame{'s' if len(frames) > 1 else ''} {frame_ranges(frames)} "
                      f"({how}); Walker cannot walk up or "
                      f"down a wall: route the path around it or give the terrain a slope there")


def _pelvis(job):
    """The deepest bone over both feet: the pelvis whose height the jerk figure follows."""
    chains = [set(job.rig.chain([b])) for b, _ in job.contacts.values()]
    shared = set.intersection(*chains)
    return max(shared) if shared else job.contacts["left_heel"][0]


CHECK_FRAMES = 16
GROUND_TOLERANCE = 0.001  # metres


def _check_grounding(job, frames, predicted, planted):
    """Blender's own evaluation of the baked Action on a few frames spread over the bake.

    Returns the frames, how far the support is from the surface on each as Blender plays it (the
    lowest contact point; in full mode the lowest point of each planted foot, where a foot is
    planted), and how far Blender puts any contact point from where Walker's pipeline put it, which
    catches whatever the numpy pipeline does not model the way Blender plays it.
    """
    check = np.unique(np.linspace(frames[0], frames[-1], min(CHECK_FRAMES, len(frames))).round().astype(int))
    points = [(job.rig.names[b], end) for b, end in (job.contacts[r] for r in CONTACT_ROLES)]
    pts = read.evaluated_points(job.armature, points, check)
    under, _, hit = job.ground.cast(pts[..., :2].reshape(-1, 2))
    gap = np.where(hit, pts[..., 2].ravel() - under[:, 2], np.inf).reshape(pts.shape[:2])
    rows = check - frames[0]
    error = np.abs(gap.min(axis=1))
    if planted is not None:
        feet = np.where(planted[rows], np.abs(gap.reshape(len(rows), 2, 2).min(axis=2)), 0.0)
        error = np.where(planted[rows].any(axis=1), feet.max(axis=1), error)
    return check, error, np.linalg.norm(pts - predicted[rows], axis=2).max(axis=1)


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
        raise WalkerError(f"armature '{ob.name}': its forward axis {axis} points straight up or down; "
                          f"pass the --forward-axis its character faces")
    psi = math.atan2(f[1], f[0])
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ rot


def _object_rotation(ob, tilt, yaw):
    """(data path, (F, n) values) of the object's rotation: its tilt, turned about Z by `yaw`.

    Blender puts the delta rotation before the keyed one (delta @ rotation), so it is taken out here,
    as the delta location is taken out of the keyed location.
    """
    mode = ob.rotation_mode
    if mode == "QUATERNION":
        delta = np.array(ob.delta_rotation_quaternion.to_matrix())
    elif mode == "AXIS_ANGLE":
        delta = np.eye(3)
    else:
        delta = np.array(Euler(ob.delta_rotation_euler, mode).to_matrix())
    turned = quat_multiply(np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)]), matrix_to_quat(tilt))
    q = quat_multiply(matrix_to_quat(delta.T), turned)
    if mode == "QUATERNION":
        return "rotation_quaternion", q
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", quat_to_axis_angle(q)
    return "rotation_euler", np.unwrap(matrix_to_euler(quat_to_matrix(q), mode), axis=0)
