"""The one bake: read -> course -> weights -> pose -> contact -> write."""

import math
import time

import bpy
import numpy as np
from mathutils import Euler

from ..blender import read, write
from ..core import course, gait, holes, quality, simplify
from ..core.errors import WalkerError, frame_ranges
from ..core.feet import plant
from ..core.grounding import ground_offsets
from ..core.pose import ROLES, blend_pose_at
from ..core.report import build_report
from ..core.rotations import (
    matrix_to_euler,
    matrix_to_quat,
    quat_multiply,
    quat_to_axis_angle,
    quat_to_matrix,
    rotation_about_z,
)
from ..core.rotations import unit as feet_unit
from ..core.slopes import weights
from . import checks
from .job import prepare, strides, walk_warnings
from .settings import Result, Settings

MAX_FRAMES = 1_000_000  # a bake of this many frames or more is refused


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
    checks.cliffs(job, c)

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
                                        np.zeros((n, 2), dtype=bool), _balls(job, mats, yaw, pos, offset))}
    final, held = paper_pts, None  # where Walker puts the contact points, and the feet it plants
    if job.legs[0] is not None:
        normal = np.stack([gait.blend_scalar(gait.WALK_NORMALS[:, k], c["w_fb"], c["w_lr"], c["theta"] >= 0,
                                             c["phi"] >= 0) for k in range(3)], axis=1)
        pose, offset, hyper = plant.plant(
            rig=job.rig, layout=job.layout, pose=pose, mats=mats, legs=job.legs, points0=world, ground_z=ground_z,
            ground=job.ground,
            planted=planted, flat=flat, clearance=height, body_rot=body_rot, position=pos,
            normal_assumed=feet_unit(np.einsum("fij,fj->fi", rotation_about_z(yaw), normal)),
            uses=settings.uses, fps=job.fps)
        del mats  # let the paper pose's matrices go before the planted pose's are worked out
        up_pts, mats = job.contact_points(pose)
        world = _world(up_pts, yaw, pos) + np.array([0, 0, 1.0]) * offset[:, None, None]
        ground_z = _ground_under(job, world, frames)
        support = np.argmin(world[..., 2] - ground_z, axis=1)
        final, held = world, planted
        figures["full"] = quality.figures(world, ground_z, planted, job.fps,
                                          (mats[pelvis][:, :3, 3] @ job.upright.T)[:, 2] + offset, hyper,
                                          _balls(job, mats, yaw, pos, offset))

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
        checked.extend(checks.grounding(job, frames, final, held))

    action = write.write_bake(armature, out_name, frames, channels, set(walks.values()), check)
    check_frames, error, model = checked
    if model.max() > checks.GROUND_TOLERANCE:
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


def _balls(job, mats, yaw, pos, offset):
    """(F, 2, 3) world balls of the feet, with the body at height `offset`."""
    return _world(job.balls(mats), yaw, pos) + np.array([0, 0, 1.0]) * offset[:, None, None]


def _ground_under(job, world, frames):
    """(F, k) terrain height under world points; an error names the frames with no ground there."""
    under, _, hit = job.ground.cast(world[..., :2].reshape(-1, 2), normals=False)
    hit = hit.reshape(world.shape[:2])
    if not hit.all():
        raise WalkerError(f"terrain '{job.ground.name}' has no ground under the feet at frames "
                          f"{frame_ranges(frames[~hit.all(axis=1)])}; extend the terrain, keep the path inside it, "
                          f"or pass --holes hold to walk on over the gaps")
    return under[:, 2].reshape(world.shape[:2])


def _pelvis(job):
    """The deepest bone over both feet: the pelvis whose height the jerk figure follows."""
    chains = [set(job.rig.chain([b])) for b, _ in job.contacts.values()]
    shared = set.intersection(*chains)
    return max(shared) if shared else job.contacts["left_heel"][0]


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
