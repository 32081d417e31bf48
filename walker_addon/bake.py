"""The one bake: read -> course -> weights -> pose -> contact -> write."""

import math
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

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


def bake(armature, terrain, path, walks, settings=None, scene=None):
    """Bake `armature` walking along `path` over `terrain`; `walks` maps ROLES to Actions."""
    t0 = time.perf_counter()
    settings = settings or Settings()
    scene = scene or bpy.context.scene
    warnings = []

    read.check_object(armature, "ARMATURE", "armature")
    if armature.parent is not None:
        raise WalkerError(f"armature '{armature.name}' is parented to '{armature.parent.name}'; clear its parent first")
    names.check_roles(walks, "Action")
    out_name = settings.action_name or f"{armature.name}_walk"
    write.check_action_name(out_name, settings.replace, set(walks.values()))
    tilt, forward = _upright(armature, settings.forward_axis)

    rig = read.rig(armature)
    preset, contacts = names.resolve_contacts(rig.names, settings.contacts)
    contact_bones = [rig.index(contacts[r][0]) for r in CONTACT_ROLES]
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
    cycle = ranges[0][1] - ranges[0][0]

    def sample(phase):
        """(5, n, width) walk samples at the given phases and the (5, width) keyed masks."""
        out = [layout.assemble(read.sample_curves(curves[r], fs + phase * (fe - fs)), len(phase))
               for r, (fs, fe) in zip(ROLES, ranges)]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    # How far each walk carries the walker per cycle, and the root drift of walks that are not in place.
    upright = tilt @ np.diag(np.array(armature.matrix_basis.to_scale()))
    root = rig.chain(contact_bones)[0]
    root_loc = layout.slices.get((rig.names[root], "location"))
    grid = gait.stride_grid(cycle)
    grid_samples, _ = sample(grid)
    strides, drift = [], np.zeros((5, layout.width))
    for k, role in enumerate(ROLES):
        mats = armature_matrices(rig, layout, grid_samples[k], contact_bones)
        pts = np.stack([bone_point(rig, mats, rig.index(contacts[r][0]), contacts[r][1]) for r in CONTACT_ROLES], 1)
        root_head = mats[root][:, :3, 3] @ upright.T
        value, moves = gait.stride(grid, pts @ upright.T, root_head, forward)
        if value is None and settings.speed is None:
            raise WalkerError(
                f"walk '{walks[role].name}': its stance foot does not travel backward and its root does not "
                f"move forward, so no stride can be derived; give --speed M/S or check --forward-axis")
        strides.append(value)
        if moves and root_loc is not None:
            drift[k, root_loc] = grid_samples[k][-1, root_loc] - grid_samples[k][0, root_loc]

    # The course: where the walker is on each frame, and the ground under it.
    ground = read.ground(terrain, bpy.context.evaluated_depsgraph_get())
    route = read.route(path, bpy.context.evaluated_depsgraph_get())
    fps = scene.render.fps / scene.render.fps_base
    f0 = scene.frame_start if settings.frame_start is None else settings.frame_start
    if settings.speed is not None and not (settings.speed > 0 and math.isfinite(settings.speed)):
        raise WalkerError(f"--speed {settings.speed} must be a positive number of metres per second")
    n_max = None
    if settings.frame_end is not None:
        if settings.frame_end < f0:
            raise WalkerError(f"the frame range {f0}-{settings.frame_end} is empty or reversed; "
                              f"give an end after the start")
        n_max = settings.frame_end - f0 + 1
    step = settings.speed / fps if settings.speed else None
    s = course.arc_lengths(route, ground, strides, cycle, step, min(n_max or MAX_FRAMES + 1, MAX_FRAMES + 1))
    n = len(s)
    if n > MAX_FRAMES:
        raise WalkerError(f"the bake would run more than {MAX_FRAMES} frames; give a shorter path or --frame-end")
    if n_max is not None and n < n_max:
        warnings.append(f"the walker reaches the end of path '{path.name}' at frame {f0 + n - 1}, "
                        f"before frame {settings.frame_end}")
    frames = f0 + np.arange(n)
    c = course.sample(route, ground, s)
    pos, heading, gpt = c["pos"], c["heading"], c["ground"]
    theta, phi, w_fb, w_lr = c["theta"], c["phi"], c["w_fb"], c["w_lr"]
    if not c["hit"].all():
        raise WalkerError(f"terrain '{terrain.name}' has no ground under path '{path.name}' at frames "
                          f"{frame_ranges(frames[~c['hit']])}; fill the holes or keep the path over the terrain")
    steep = np.degrees(np.maximum(np.abs(theta), np.abs(phi))) > 45
    if steep.any():
        warnings.append(f"slopes past 45° at frames {frame_ranges(frames[steep])}: the weights are clamped to 1")

    # The pose: every walk sampled once per distinct phase, blended per frame.
    uphill, left_high = theta >= 0, phi >= 0
    phase_u, phase_idx = np.unique(np.round(gait.phases(n, cycle), 9), return_inverse=True)
    samples, has = sample(phase_u)
    samples -= phase_u[None, :, None] * drift[:, None, :]
    pose = blend_pose(samples[:, phase_idx.ravel()], has, layout, w_fb, w_lr, uphill, left_high)

    # Grounding: contact points in the world with the body at height 0, then the offset that lands them.
    yaw = np.unwrap(np.arctan2(heading[:, 1], heading[:, 0]))
    mats = armature_matrices(rig, layout, pose, contact_bones)
    pts = np.stack([bone_point(rig, mats, rig.index(contacts[r][0]), contacts[r][1]) for r in CONTACT_ROLES], 1)
    c, sn = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    up = pts @ upright.T
    world = np.stack([c * up[..., 0] - sn * up[..., 1] + pos[:, :1], sn * up[..., 0] + c * up[..., 1] + pos[:, 1:],
                      up[..., 2]], axis=-1)
    cgpt, _, chit = ground.cast(world[..., :2].reshape(-1, 2))
    chit = chit.reshape(n, 4)
    if not chit.all():
        raise WalkerError(f"terrain '{terrain.name}' has no ground under the feet at frames "
                          f"{frame_ranges(frames[~chit.all(axis=1)])}; extend the terrain or keep the path inside it")
    ground_z = cgpt[:, 2].reshape(n, 4)
    offset, support = ground_offsets(world, ground_z)
    z_written = offset.astype(np.float32).astype(float)
    error = np.abs(world[np.arange(n), support, 2] + z_written - ground_z[np.arange(n), support])

    # Output: the route and heading on the object, every keyed pose channel, one key per frame.
    location = np.column_stack([pos, offset])
    rot_path, rotation = _object_rotation(armature, tilt, yaw)
    channels = [("location", i, "Object Transforms", location[:, i]) for i in range(3)]
    channels += [(rot_path, i, "Object Transforms", rotation[:, i]) for i in range(rotation.shape[1])]
    for bone, prop in layout.groups:
        sl = layout.slices[(bone, prop)]
        path_ = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'
        channels += [(path_, i, bone, pose[:, sl.start + i]) for i in range(sl.stop - sl.start)]
    action = write.write_bake(armature, out_name, frames, channels, set(walks.values()))

    report = build_report(
        frames=frames, theta=theta, phi=phi, w_fb=w_fb, w_lr=w_lr, ground=gpt, position=pos, heading=heading,
        offset=offset, support=support, error=error, s=s, fps=fps, strides=dict(zip(ROLES, strides)),
        seconds=time.perf_counter() - t0, casts=ground.casts, contacts_preset=preset, action=action.name,
        warnings=warnings)
    return Result(action, report, warnings)


def _upright(ob, axis):
    """The object's rotation with its heading taken out, and the forward axis it then points along.

    The rig's facing is `axis` in its own local space; turning the object so that axis points
    along world +X leaves only its tilt (say, a Y-up import rotated upright), so a bake can start
    from any heading, a previous bake's included.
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
    tilt = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ rot
    return tilt, np.array([1.0, 0.0, 0.0])


def _object_rotation(ob, tilt, yaw):
    """(data path, (F, n) values) of the object's rotation: its tilt, turned about Z by `yaw`."""
    q0 = matrix_to_quat(tilt)
    q = quat_multiply(np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)]), q0)
    mode = ob.rotation_mode
    if mode == "QUATERNION":
        return "rotation_quaternion", q
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", quat_to_axis_angle(q)
    return "rotation_euler", np.unwrap(matrix_to_euler(quat_to_matrix(q), mode), axis=0)

