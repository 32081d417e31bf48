"""The one bake: read -> course -> weights -> pose -> contact -> write."""

import math
import time
from dataclasses import dataclass, field

import bpy
import numpy as np
from mathutils import Euler

from .blender import read, write
from .core import course, gait, names
from .core.contact import CONTACT_ROLES, ground_offsets
from .core.errors import WalkerError, frame_ranges
from .core.fk import armature_matrices, bone_point
from .core.pose import PROPS, ROLES, Layout, blend_pose
from .core.report import build_report
from .core.rotations import matrix_to_euler, matrix_to_quat, quat_multiply, quat_to_axis_angle, quat_to_matrix

AXES = {"X": (1, 0, 0), "-X": (-1, 0, 0), "Y": (0, 1, 0), "-Y": (0, -1, 0), "Z": (0, 0, 1), "-Z": (0, 0, -1)}
MAX_FRAMES = 1_000_000


@dataclass
class Settings:
    frame_start: int | None = None   # default: the scene's start
    frame_end: int | None = None     # default: where the walker reaches the end of the path
    speed: float | None = None       # m/s; default: stride-matched
    forward_axis: str = "-Y"         # the armature's local axis its character faces
    contacts: dict | None = None     # {role: "BONE:head|tail"}; default: found from bone names
    action_name: str | None = None   # default: "<armature>_walk"
    replace: bool = False
    paper: bool = False              # the paper's method only (everything beyond it is issue 5's)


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
    layout = Layout(sorted(keyed, key=lambda g: (rig.index(g[0]), PROPS.index(g[1]))))
    ranges = [tuple(walks[r].frame_range) for r in ROLES]
    for role, (fs, fe) in zip(ROLES, ranges):
        if fe - fs < 1:
            raise WalkerError(f"Action '{walks[role].name}' ({role} walk) spans {fe - fs:g} frames; "
                              f"a cycle needs more than one")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return Job(
        armature=armature, walks=walks, settings=settings, rig=rig, preset=preset,
        contacts={r: (rig.index(b), end) for r, (b, end) in points.items()}, curves=curves, layout=layout,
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
    values, drift = [], np.zeros((5, job.layout.width))
    for k, role in enumerate(ROLES):
        pts, mats = job.contact_points(samples[k])
        root_head = None if root is None else mats[root][:, :3, 3] @ job.upright.T
        value, moves = gait.stride(grid, pts, root_head, np.array([1.0, 0.0, 0.0]))
        if value is None and job.settings.speed is None:
            raise WalkerError(
                f"walk '{job.walks[role].name}': its stance foot does not travel backward and its root does "
                f"not move forward, so no stride can be derived; give --speed M/S or check --forward-axis")
        values.append(value)
        if moves:
            drift[k, root_loc] = samples[k][-1, root_loc] - samples[k][0, root_loc]
    return values, drift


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
    s = course.arc_lengths(job.route, job.ground, stride_values, job.cycle, step, min(n_max or MAX_FRAMES + 1,
                                                                                        MAX_FRAMES + 1))
    if len(s) > MAX_FRAMES:
        raise WalkerError(f"the bake would run more than {MAX_FRAMES} frames; give a shorter path or --frame-end")
    if n_max is not None and len(s) < n_max:
        job.warnings.append(f"the walker reaches the end of path '{job.route.name}' at frame "
                            f"{job.f0 + len(s) - 1}, before frame {settings.frame_end}")
    c = course.sample(job.route, job.ground, s)
    c["s"], c["frames"] = s, job.f0 + np.arange(len(s))
    steep = np.degrees(np.maximum(np.abs(c["theta"]), np.abs(c["phi"]))) > 45
    if steep.any():
        job.warnings.append(f"slopes past 45° at frames {frame_ranges(c['frames'][steep])}: "
                            f"the weights are clamped to 1")
    return c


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
    stride_values, drift = strides(job)
    c = plan(job, stride_values)
    frames, n = c["frames"], len(c["frames"])
    if not c["hit"].all():
        raise WalkerError(f"terrain '{job.ground.name}' has no ground under path '{job.route.name}' at frames "
                          f"{frame_ranges(frames[~c['hit']])}; fill the holes or keep the path over the terrain")

    # The pose: every walk sampled once per distinct phase, blended per frame.
    progress(0.4, f"Blending {n} frames")
    phase_u, phase_idx = np.unique(np.round(gait.phases(n, job.cycle), 9), return_inverse=True)
    samples, has = job.sample(phase_u)
    samples -= phase_u[None, :, None] * drift[:, None, :]
    pose = blend_pose(samples[:, phase_idx.ravel()], has, job.layout, c["w_fb"], c["w_lr"],
                      c["theta"] >= 0, c["phi"] >= 0)

    # Grounding: contact points in the world with the body at height 0, then the offset that lands them.
    progress(0.6, "Grounding the feet")
    yaw = np.unwrap(np.arctan2(c["heading"][:, 1], c["heading"][:, 0]))
    up, _ = job.contact_points(pose)
    cos, sin, pos = np.cos(yaw)[:, None], np.sin(yaw)[:, None], c["pos"]
    world = np.stack([cos * up[..., 0] - sin * up[..., 1] + pos[:, :1],
                      sin * up[..., 0] + cos * up[..., 1] + pos[:, 1:], up[..., 2]], axis=-1)
    under, _, hit = job.ground.cast(world[..., :2].reshape(-1, 2))
    hit = hit.reshape(n, 4)
    if not hit.all():
        raise WalkerError(f"terrain '{job.ground.name}' has no ground under the feet at frames "
                          f"{frame_ranges(frames[~hit.all(axis=1)])}; extend the terrain or keep the path inside it")
    ground_z = under[:, 2].reshape(n, 4)
    offset, support = ground_offsets(world, ground_z)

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
    action = write.write_bake(armature, out_name, frames, channels, set(walks.values()))
    check_frames, error = _check_grounding(job, frames)
    if error.max() > GROUND_TOLERANCE:
        job.warnings.append(
            f"as Blender plays the bake, the lowest contact point is {error.max() * 1000:.1f} mm off the ground "
            f"on frame {check_frames[error.argmax()]}: the rig does something Walker's FK does not model")

    report = build_report(
        frames=frames, theta=c["theta"], phi=c["phi"], w_fb=c["w_fb"], w_lr=c["w_lr"], ground=c["ground"],
        position=pos, heading=c["heading"], offset=offset, support=support, check_frames=check_frames,
        check_error=error, s=c["s"], fps=job.fps,
        strides=dict(zip(ROLES, stride_values)), seconds=time.perf_counter() - t0, casts=job.ground.casts,
        contacts_preset=job.preset, action=action.name, warnings=job.warnings)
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


CHECK_FRAMES = 16
GROUND_TOLERANCE = 0.001  # metres


def _check_grounding(job, frames):
    """Blender's own evaluation of the baked Action on a few frames spread over the bake: the frames,
    and how far the lowest contact point is from the surface on each. It catches whatever the numpy
    pipeline does not model the way Blender plays it."""
    check = np.unique(np.linspace(frames[0], frames[-1], min(CHECK_FRAMES, len(frames))).round().astype(int))
    points = [(job.rig.names[b], end) for b, end in (job.contacts[r] for r in CONTACT_ROLES)]
    pts = read.evaluated_points(job.armature, points, check)
    under, _, hit = job.ground.cast(pts[..., :2].reshape(-1, 2))
    gap = np.where(hit, pts[..., 2].ravel() - under[:, 2], np.inf).reshape(pts.shape[:2])
    return check, np.abs(gap.min(axis=1))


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
