"""What the base walks say before any frame is baked: each walk's stride and root travel, its
feet's contact phases, the phase maps that bring the walks in step, and warnings about walks that
blend badly."""

from dataclasses import dataclass

import numpy as np

from ..core import gait, sync
from ..core.errors import WalkerError
from ..core.pose import ROLES
from .job import travel_root

CYCLIC_TOLERANCE = 1e-3  # a walk's last frame may differ from its first by this (metres, radians)


LENGTH_RATIO = 1.25  # walks whose cycle lengths differ by more than this factor are warned of


FORWARD = np.array([1.0, 0.0, 0.0])  # the walker's facing in the upright frame

IN_STEP = 0.5  # frames: a walk whose foot events all lie this close to the flat walk's plays as keyed


@dataclass
class Cycles:
    """The five walks measured over one cycle."""

    strides: list  # metres per cycle, ROLES order (None where no stride shows and --speed is given)
    drift: np.ndarray  # (5, width) root travel per cycle, taken out of walks not in place
    contacts: np.ndarray  # (planted, flat, height; walk, phase, foot): each walk's contact phases
    grounds: np.ndarray  # (walk, foot) each walk's own ground: the height its planted feet rest at
    normals: np.ndarray  # (walk, 3) that ground's normal in the upright frame: the plane its planted feet rest on


def measure(job):
    """The walks' strides and contact phases, the walks brought in step (job.warps), and the
    warnings about them (into job.warnings)."""
    cycles = Cycles(*strides(job))
    job.warnings += walk_warnings(job, cycles.drift)
    job.warnings += in_step(job, cycles)
    return cycles


def strides(job):
    """Each walk's stride in metres per cycle, the root drift to take out of walks not in place, and
    each walk's contact phases and ground."""
    grid = gait.stride_grid(job.cycle)
    samples, _ = job.sample(grid)
    # Root motion is carried by the topmost bone over both feet whose location is keyed.
    root = travel_root(job.rig, job.contacts.values(), job.layout.slices)
    root_loc = job.layout.slices.get((job.rig.names[root], "location")) if root is not None else None
    values, drift, planted, grounds, normals = [], np.zeros((5, job.layout.width)), [], [], []
    m = len(grid)
    all_pts, all_mats = job.contact_points(samples.reshape(-1, job.layout.width))  # the five walks in one FK
    for k, role in enumerate(ROLES):
        pts = all_pts[k * m : (k + 1) * m]
        root_head = None if root is None else all_mats[root][k * m : (k + 1) * m, :3, 3] @ job.upright.T
        value, moves = gait.stride(grid, pts, root_head, FORWARD)
        travel = root_head[-1] - root_head[0] if moves else np.zeros(3)
        phases, ground, normal = gait.planted(grid, pts, FORWARD, travel, value, gait.WALK_NORMALS[k])
        planted.append(phases)
        grounds.append(ground)
        normals.append(normal)
        if value is None and job.settings.speed is None:
            raise WalkerError(
                f"walk '{job.walks[role].name}': its stance foot does not travel backward and its root does "
                f"not move forward, so no stride can be derived; give --speed M/S or check --forward-axis"
            )
        values.append(value)
        if moves:
            drift[k, root_loc] = samples[k][-1, root_loc] - samples[k][0, root_loc]
    # contacts (planted, flat, height; walk, phase, foot), grounds (walk, foot), normals (walk, 3)
    return values, drift, np.array(planted).transpose(1, 0, 2, 3), np.array(grounds), np.array(normals)


def walk_warnings(job, drift):
    """Warnings about base walks that blend badly: a walk whose last frame is not its first, and cycle
    lengths far apart."""
    out = []
    ends, has = job.sample(np.array([0.0, 1.0]))
    gap = np.abs(ends[:, 1] - ends[:, 0] - drift)
    for (_, prop), sl in job.layout.slices.items():
        if prop == "rotation_quaternion":  # q and -q are one rotation
            gap[:, sl] = np.minimum(gap[:, sl], np.abs(ends[:, 1, sl] + ends[:, 0, sl]))
    names_ = {
        i: f"{b} {p}[{i - sl.start}]" for (b, p), sl in job.layout.slices.items() for i in range(sl.start, sl.stop)
    }
    given = [(k, role) for k, role in enumerate(ROLES) if role in job.walks]  # a walk left out plays the flat one
    for k, role in given:
        worst = int(np.argmax(np.where(has[k], gap[k], 0.0)))
        if has[k, worst] and gap[k, worst] > CYCLIC_TOLERANCE:
            (fs, fe), walk = job.ranges[k], job.walks[role].name
            out.append(
                f"walk '{walk}' is not cyclic: its last frame {fe:g} differs from its first {fs:g} "
                f"({names_[worst]} by {gap[k, worst]:.3g}), so the bake jumps at every cycle; "
                f"key its last frame as its first"
            )
    lengths = [job.ranges[k][1] - job.ranges[k][0] for k, _ in given]
    if max(lengths) > LENGTH_RATIO * min(lengths):
        listed = ", ".join(f"'{job.walks[r].name}' {n:g}" for (_, r), n in zip(given, lengths))
        out.append(
            f"the walks' cycle lengths differ a lot (frames: {listed}); each plays at the flat walk's "
            f"{lengths[0]:g} frames a cycle, the others sped up or slowed down: make them one length"
        )
    return out


def in_step(job, cycles):
    """Bring each walk whose foot events differ from the flat walk's in step (eq. 9c): its phase map
    into job.warps and its contact phases taken at the mapped phases. Returns the warnings about the
    walks whose events cannot be matched, which play as keyed."""
    grid = gait.stride_grid(job.cycle)
    found = foot_events(job, cycles.drift)
    flat, flat_steps = found[0]
    if flat is None:
        return []
    out, frame = [], 1.0 / job.cycle
    for k, (events, steps) in enumerate(found[1:], 1):
        if events is None or (steps != flat_steps).any():
            why = (
                f"its left and right feet take {steps[0]} and {steps[1]} steps a cycle, the flat walk's "
                f"{flat_steps[0]} and {flat_steps[1]}"
            )
        elif (np.abs((events - flat + 0.5) % 1.0 - 0.5) <= IN_STEP * frame).all():
            continue
        else:
            job.warps[k], why = sync.phase_map(flat, events, frame)
        if why:
            out.append(
                f"walk '{job.walks[ROLES[k]].name}' could not be brought in step with '{job.walks['flat'].name}' "
                f"({why}), so blended they are out of step and the feet slip: make each walk one gait cycle "
                f"with the flat walk's steps"
            )
    warped = [k for k, knots in enumerate(job.warps) if knots is not None]
    if warped:
        pts = _in_place_points(job, cycles.drift, grid)
        for k in warped:
            phases, cycles.grounds[k], cycles.normals[k] = gait.planted(
                grid, pts[k], FORWARD, np.zeros(3), cycles.strides[k], gait.WALK_NORMALS[k]
            )
            cycles.contacts[:, k] = phases
    return out


def plane_notes(job, cycles):
    """A note for each walk given whose ground is not the one its slot is for (gait.PLANE_OFF), as flat
    cycles given as slope walks: nothing is wrong, as its heights are measured over its own ground,
    but the user should know which walk and both angles."""
    out = []
    for k, role in enumerate(ROLES):
        slot, found = gait.WALK_NORMALS[k], cycles.normals[k]
        apart = gait.angle(slot, found)
        if role in job.walks and apart >= gait.PLANE_OFF:
            out.append(
                f"walk '{job.walks[role].name}' ({role.replace('_', ' ')} walk) was made on ground tilted "
                f"{gait.tilt(found):.0f}°, {apart:.0f}° off the {gait.tilt(slot):.0f}° its slot is for: its "
                f"feet are measured over the ground they rest on"
            )
    return out


def foot_events(job, drift):
    """Per walk, its foot events' phases (4,) in its own cycle, or None, and the steps (2,) each
    foot takes a cycle (sync.foot_events)."""
    grid = gait.stride_grid(job.cycle)
    return [sync.foot_events(feet) for feet in _forward(_in_place_points(job, drift, grid))]


def _in_place_points(job, drift, grid):
    """(5, n, 4, 3) each walk's heel and toe points at the grid's phases (job.walk_phases), in the
    upright frame, with its root travel taken out."""
    samples, _ = job.sample(grid)
    samples -= job.walk_phases(grid)[:, :, None] * drift[:, None, :]
    pts, _ = job.contact_points(samples.reshape(-1, job.layout.width))  # the five walks in one FK
    return pts.reshape(len(ROLES), len(grid), 4, 3)


def _forward(pts):
    """(5, n, 2) each foot's forward position: its heel and toe's mean along +X of the upright frame."""
    return pts.reshape(*pts.shape[:2], 2, 2, 3).mean(axis=3)[..., 0]
