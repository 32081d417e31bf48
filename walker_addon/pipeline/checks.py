"""Checks on a bake's course and on its result as Blender plays it."""

import math
from dataclasses import dataclass

import numpy as np

from ..blender import read
from ..core import course, holes
from ..core.errors import WalkerError, frame_ranges
from ..core.grounding import CONTACT_ROLES

CLIFF_SLOPE = math.tan(math.radians(80))  # ground rising or falling steeper than this is a cliff


def cliffs(job, c):
    """Refuse ground under the path that rises or falls at once: a wall, or a face whose normal is level."""
    grid = c.grid if c.grid is not None else course.along(job.route, job.ground, c.s[-1] + course.GRID)
    s, z, hit = grid.s, grid.ground[:, 2], grid.hit
    if isinstance(job.ground, holes.HeldGround):  # only the terrain's own ground: holds are warned of
        hit = hit & ~job.ground.holes(grid.pos)
    inside = s <= c.s[-1] + course.GRID
    both = hit[:-1] & hit[1:] & inside[1:]
    rise = np.where(both, np.diff(np.where(hit, z, 0.0)), 0.0)
    steep = np.abs(rise) > CLIFF_SLOPE * np.diff(s)
    level = hit & inside & (np.abs(np.where(hit, grid.normal[:, 2], 1.0)) < math.cos(math.radians(80)))
    spots = np.flatnonzero(steep | level[1:] | level[:-1])
    if not len(spots):
        return
    i = spots[0]
    frames = c.frames[(c.s >= s[i] - course.GRID) & (c.s <= s[i + 1] + course.GRID)]
    if not len(frames):
        frames = c.frames[[int(np.argmin(np.abs(c.s - s[i])))]]
    rises = f"rises {rise[i]:.2f} m" if rise[i] > 0 else f"drops {-rise[i]:.2f} m"
    how = f"the ground {rises} within {s[i + 1] - s[i]:.2f} m" if steep[i] else "the ground's normal is level"
    raise WalkerError(
        f"terrain '{job.ground.name}' has a vertical cliff under path '{job.route.name}' "
        f"{s[i]:.2f} m along it, at frame{'s' if len(frames) > 1 else ''} {frame_ranges(frames)} "
        f"({how}); Walker cannot walk up or "
        f"down a wall: route the path around it or give the terrain a slope there"
    )


CHECK_FRAMES = 16
GROUND_TOLERANCE = 0.001  # metres


@dataclass
class Playback:
    """What Blender's own evaluation of the baked Action showed on the frames it checked."""

    frames: np.ndarray  # the frames checked
    ground_error: np.ndarray  # metres the support is off the surface on each
    model_error: np.ndarray  # metres the furthest contact point is from where Walker put it


def warn_off_model(job, played):
    """Warn where Blender puts a contact point elsewhere than Walker's pipeline did."""
    worst = played.model_error.max()
    if worst > GROUND_TOLERANCE:
        job.warnings.append(
            f"as Blender plays the bake, a contact point is {worst * 1000:.1f} mm from where Walker put it "
            f"on frame {played.frames[played.model_error.argmax()]}, and the support "
            f"{played.ground_error.max() * 1000:.1f} mm off the ground: the rig does something Walker's FK "
            f"does not model"
        )


def grounding(job, frames, predicted, planted):
    """Blender's own evaluation of the baked Action on a few frames spread over the bake.

    A Playback: the frames, how far the support is from the surface on each as Blender plays it (the
    lowest contact point; in full mode the lowest point of each planted foot, where a foot is
    planted), and how far Blender puts any contact point from where Walker's pipeline put it, which
    catches whatever the numpy pipeline does not model the way Blender plays it.
    """
    check = np.unique(np.linspace(frames[0], frames[-1], min(CHECK_FRAMES, len(frames))).round().astype(int))
    points = [(job.rig.names[b], end) for b, end in (job.contacts[r] for r in CONTACT_ROLES)]
    pts = read.evaluated_points(job.armature, points, check)
    under, _, hit = job.ground.cast(pts[..., :2].reshape(-1, 2), normals=False)
    gap = np.where(hit, pts[..., 2].ravel() - under[:, 2], np.inf).reshape(pts.shape[:2])
    rows = check - frames[0]
    error = np.abs(gap.min(axis=1))
    if planted is not None:
        feet = np.where(planted[rows], np.abs(gap.reshape(len(rows), 2, 2).min(axis=2)), 0.0)
        error = np.where(planted[rows].any(axis=1), feet.max(axis=1), error)
    return Playback(check, error, np.linalg.norm(pts - predicted[rows], axis=2).max(axis=1))
