"""What the base walks say before any frame is baked: each walk's stride and root travel, its
feet's contact phases, and warnings about walks that blend badly."""

from dataclasses import dataclass

import numpy as np

from ..core import gait
from ..core.errors import WalkerError
from ..core.pose import ROLES
from ..core.runs import longest_circular_run_start

CYCLIC_TOLERANCE = 1e-3  # a walk's last frame may differ from its first by this (metres, radians)


LENGTH_RATIO = 1.25  # walks whose cycle lengths differ by more than this factor are warned of


PHASE_TOLERANCE = 0.1  # of a cycle: walks whose feet land further apart than this are warned of


@dataclass
class Cycles:
    """The five walks measured over one cycle."""

    strides: list  # metres per cycle, ROLES order (None where no stride shows and --speed is given)
    drift: np.ndarray  # (5, width) root travel per cycle, taken out of walks not in place
    contacts: np.ndarray  # (planted, flat, height; walk, phase, foot): each walk's contact phases
    grounds: np.ndarray  # (walk, foot) each walk's own ground: the height its planted feet rest at


def measure(job):
    """The walks' strides and contact phases, and the warnings about them (into job.warnings)."""
    cycles = Cycles(*strides(job))
    job.warnings += walk_warnings(job, cycles.drift)
    return cycles


def strides(job):
    """Each walk's stride in metres per cycle, the root drift to take out of walks not in place, and
    each walk's contact phases and ground."""
    grid = gait.stride_grid(job.cycle)
    samples, _ = job.sample(grid)
    # Root motion is carried by the topmost bone over both feet whose location is keyed.
    carriers = [b for b in sorted(job.over_both_feet()) if (job.rig.names[b], "location") in job.layout.slices]
    root = carriers[0] if carriers else None
    root_loc = job.layout.slices.get((job.rig.names[root], "location")) if root is not None else None
    values, drift, planted, grounds = [], np.zeros((5, job.layout.width)), [], []
    m = len(grid)
    all_pts, all_mats = job.contact_points(samples.reshape(-1, job.layout.width))  # the five walks in one FK
    for k, role in enumerate(ROLES):
        pts = all_pts[k * m : (k + 1) * m]
        root_head = None if root is None else all_mats[root][k * m : (k + 1) * m, :3, 3] @ job.upright.T
        value, moves = gait.stride(grid, pts, root_head, np.array([1.0, 0.0, 0.0]))
        travel = root_head[-1] - root_head[0] if moves else np.zeros(3)
        phases, ground = gait.planted(grid, pts, np.array([1.0, 0.0, 0.0]), travel, value, gait.WALK_NORMALS[k])
        planted.append(phases)
        grounds.append(ground)
        if value is None and job.settings.speed is None:
            raise WalkerError(
                f"walk '{job.walks[role].name}': its stance foot does not travel backward and its root does "
                f"not move forward, so no stride can be derived; give --speed M/S or check --forward-axis"
            )
        values.append(value)
        if moves:
            drift[k, root_loc] = samples[k][-1, root_loc] - samples[k][0, root_loc]
    # contacts (planted, flat, height; walk, phase, foot), grounds (walk, foot)
    return values, drift, np.array(planted).transpose(1, 0, 2, 3), np.array(grounds)


def walk_warnings(job, drift):
    """Warnings about base walks that blend badly: a walk whose last frame is not its first, cycle
    lengths far apart, and feet landing at phases far apart (each walk's contact frames given)."""
    out = []
    ends, has = job.sample(np.array([0.0, 1.0]))
    gap = np.abs(ends[:, 1] - ends[:, 0] - drift)
    for (_, prop), sl in job.layout.slices.items():
        if prop == "rotation_quaternion":  # q and -q are one rotation
            gap[:, sl] = np.minimum(gap[:, sl], np.abs(ends[:, 1, sl] + ends[:, 0, sl]))
    names_ = {
        i: f"{b} {p}[{i - sl.start}]" for (b, p), sl in job.layout.slices.items() for i in range(sl.start, sl.stop)
    }
    for k, role in enumerate(ROLES):
        worst = int(np.argmax(np.where(has[k], gap[k], 0.0)))
        if has[k, worst] and gap[k, worst] > CYCLIC_TOLERANCE:
            (fs, fe), walk = job.ranges[k], job.walks[role].name
            out.append(
                f"walk '{walk}' is not cyclic: its last frame {fe:g} differs from its first {fs:g} "
                f"({names_[worst]} by {gap[k, worst]:.3g}), so the bake jumps at every cycle; "
                f"key its last frame as its first"
            )
    lengths = [fe - fs for fs, fe in job.ranges]
    if max(lengths) > LENGTH_RATIO * min(lengths):
        listed = ", ".join(f"'{job.walks[r].name}' {n:g}" for r, n in zip(ROLES, lengths))
        out.append(
            f"the walks' cycle lengths differ a lot (frames: {listed}); each plays at the flat walk's "
            f"{lengths[0]:g} frames a cycle, the others sped up or slowed down: make them one length"
        )
    lands = _landings(job, drift)
    for side, foot in (("left", 0), ("right", 1)):
        p0 = lands[0][foot]
        if p0 is None:
            continue
        far = [
            k
            for k in range(1, len(ROLES))
            if lands[k][foot] is not None and abs((lands[k][foot] - p0 + 0.5) % 1.0 - 0.5) > PHASE_TOLERANCE
        ]
        if far:
            at = [f"frame {_frame_at(job, k, lands[k][foot])} of '{job.walks[ROLES[k]].name}'" for k in [0, *far]]
            out.append(
                f"the walks' contact frames differ a lot: the {side} foot lands on {', '.join(at)}; "
                f"blended out of step the feet slip: shift the cycles so the feet land together"
            )
    return out


def _landings(job, drift):
    """Per walk, per foot, the phase at which the foot lands: where, with any root travel taken out, it
    starts its longest run of moving backward (stance); None if it never changes direction. Speed
    alone tells it, whatever ground the walk was made on."""
    grid = gait.stride_grid(job.cycle)
    samples, _ = job.sample(grid)
    samples -= grid[None, :, None] * drift[:, None, :]
    out = []
    all_pts, _ = job.contact_points(samples.reshape(-1, job.layout.width))  # the five walks in one FK
    for k in range(len(ROLES)):
        pts = all_pts[k * len(grid) : (k + 1) * len(grid)]
        foot = pts.reshape(len(grid), 2, 2, 3).mean(axis=2)[..., 0]  # forward is +X in the upright frame
        back = np.gradient(foot, grid, axis=0)[:-1] < 0  # phase 1 is phase 0 again
        out.append([longest_circular_run_start(back[:, f]) for f in range(2)])
    return [[None if i is None else i / (len(grid) - 1) for i in walk] for walk in out]


def _frame_at(job, k, phase):
    fs, fe = job.ranges[k]
    return f"{fs + phase * (fe - fs):.0f}"
