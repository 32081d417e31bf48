"""Checks on a bake's course and on its result as Blender plays it."""

import math
from dataclasses import dataclass

import numpy as np

from ..blender import read
from ..core import course, holes
from ..core.errors import WalkerError, frame_ranges
from ..core.grounding import CONTACT_ROLES
from ..core.runs import intervals
from .drive import deform_points

CLIFF_SLOPE = math.tan(math.radians(80))  # ground rising or falling steeper than this is a cliff


def cliffs(job, c):
    """Refuse ground under the path that rises or falls at once: a wall, or a face whose normal is level."""
    grid = c.grid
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


SPREAD_FRAMES = 16  # frames spread evenly over the bake, which the default check always plays
# The default check plays at most CHECK_MIN frames, or CHECK_SHARE of a longer bake's: Blender's
# frame_set costs about four times a full-mode bake's own time a frame (benchmarks/bench_bake.py),
# so this keeps the check near a tenth of the bake.
CHECK_MIN = 64
CHECK_SHARE = 0.015


@dataclass
class Playback:
    """What Blender's own evaluation of the baked Action showed on the frames it checked."""

    verify: str  # the rule that chose the frames: Settings.verify
    frames: np.ndarray  # the frames checked
    ground_error: np.ndarray  # metres the support is off the surface on each
    model_error: np.ndarray  # metres the furthest contact point is from where Walker put it


GROUND_LIMIT = 0.005  # metres a planted foot may be off the ground, or any contact point under it
MODEL_LIMIT = 0.002  # metres Blender may put a contact point from where Walker put it
ROUNDING_LIMIT = GROUND_LIMIT / 5  # metres Blender's float32 keys may round the walker's position by
# The farthest coordinate whose float32 rounding (half its spacing) stays within ROUNDING_LIMIT: 32.8 km.
FAR = 2.0 ** (math.floor(math.log2(ROUNDING_LIMIT)) + 25)


def refuse_far(job, c):
    """Refuse a course so far from the world origin that Blender's single-precision keys (and
    matrices) round the walker's position by more than ROUNDING_LIMIT."""
    where = np.column_stack([c.pos, np.where(c.hit, c.ground[:, 2], 0.0)])
    rounding = float(np.spacing(np.float32(np.abs(where).max()))) / 2
    if rounding <= ROUNDING_LIMIT:
        return
    raise WalkerError(
        f"path '{job.route.name}' runs {np.linalg.norm(where, axis=1).max() / 1000:.1f} km from the world origin, "
        f"where Blender's single-precision keys round positions by up to {rounding * 1000:.1f} mm; move the "
        f"scene nearer the origin (within {FAR / 1000:.1f} km)"
    )


def _limit(job, own):
    """The limit in metres: the check's own, or what --allow-ground-error accepts if that is more."""
    allowed = job.settings.allow_ground_error
    return own if allowed is None else max(own, allowed / 1000)


def refuse_off_ground(job, course, placed):
    """Refuse a bake whose planted feet Walker's own model leaves more than GROUND_LIMIT off the
    ground, or with a contact point that far under it, where the leg IK puts them on the ground (with
    --no-foot-ik the feet go where the blend puts them), before anything is written; an error
    --allow-ground-error accepts is warned of instead."""
    if not placed.ik:
        return
    gap = placed.points[..., 2] - placed.ground_z  # (F, 4)
    under = np.maximum(-gap, 0.0).max(axis=1)
    off = np.where(placed.planted, np.abs(gap.reshape(-1, 2, 2).min(axis=2)), 0.0).max(axis=1)
    worst = np.maximum(under, off)
    if worst.max() <= GROUND_LIMIT:
        return
    f = int(worst.argmax())
    what = (
        f"a contact point is {under[f] * 1000:.1f} mm under the ground"
        if under[f] >= off[f]
        else (f"a planted foot is {off[f] * 1000:.1f} mm off the ground")
    )
    said = (
        f"{what} on frame {course.frames[f]} (more than {GROUND_LIMIT * 1000:g} mm off on frames "
        f"{frame_ranges(course.frames[worst > GROUND_LIMIT])}): the leg cannot put the foot on the ground there"
    )
    _refuse_or_accept(
        job,
        said,
        worst.max(),
        GROUND_LIMIT,
        "the ground may be too steep or rough there for the walks: smooth it or route the path around it",
    )


def refuse_simplified(job, frames, moved):
    """Refuse, before anything is written, --simplify keys that put a contact point more than
    MODEL_LIMIT from where the dense bake puts it on any frame (`moved`, metres a frame)."""
    if moved.max() <= MODEL_LIMIT:
        return
    f, tol = int(moved.argmax()), job.settings.simplify
    said = (
        f"--simplify {tol:g} puts a contact point {moved[f] * 1000:.1f} mm from where the dense bake puts it on frame "
        f"{frames[f]} (more than {MODEL_LIMIT * 1000:g} mm on frames {frame_ranges(frames[moved > MODEL_LIMIT])})"
    )
    _refuse_or_accept(job, said, moved.max(), MODEL_LIMIT, f"lower --simplify {tol:g} or leave it out")


def refuse_played(job, played, ik):
    """Refuse a bake that Blender plays with a contact point more than MODEL_LIMIT from where Walker
    put it, or (where the leg IK plants the feet) a planted foot more than GROUND_LIMIT off the
    ground, on a checked frame."""
    model, ground = played.model_error, played.ground_error
    if model.max() > MODEL_LIMIT:
        f = int(model.argmax())
        said = (
            f"as Blender plays the bake, a contact point is {model[f] * 1000:.1f} mm from where Walker put it on "
            f"frame {played.frames[f]}, and the support {ground[f] * 1000:.1f} mm off the ground"
        )
        _refuse_or_accept(
            job,
            said,
            model.max(),
            MODEL_LIMIT,
            _simplify_first(
                "the rig does something Walker's FK does not model "
                "(a driver, a modifier on the rig, a frame-change handler): remove it or bake it first",
                job,
            ),
        )
    if ik and ground.max() > GROUND_LIMIT:
        f = int(ground.argmax())
        said = f"as Blender plays the bake, a planted foot is {ground[f] * 1000:.1f} mm off the ground on frame "
        said += str(played.frames[f])
        cause = _simplify_first("the rig does something Walker's model leaves out", job)
        _refuse_or_accept(job, said, ground.max(), GROUND_LIMIT, cause)


def _simplify_first(cause, job):
    """The playback check's likely cause, --simplify first when it is set: its keys are interpolated."""
    tol = job.settings.simplify
    return cause if tol is None else f"--simplify {tol:g} may put it there: lower it or leave it out; or {cause}"


def _refuse_or_accept(job, said, worst, own, cause):
    """Raise `said`, with its likely cause and how to accept it, unless --allow-ground-error covers `worst`."""
    if worst <= _limit(job, own):
        job.warnings.append(f"{said}; accepted by --allow-ground-error {job.settings.allow_ground_error:g}")
        return
    raise WalkerError(
        f"{said}; nothing was written. {cause[0].upper()}{cause[1:]}, or pass --allow-ground-error "
        f"{math.ceil(worst * 1000)} to accept it"
    )


def checked_rows(course, placed, verify):
    """The rows (sorted) of the frames the playback check plays: every one for verify "all"; else the
    SPREAD_FRAMES spread evenly, then risky_rows in their order, up to the budget (CHECK_MIN, or
    CHECK_SHARE of the frames): the same bake checks the same frames every time."""
    n = len(course.frames)
    if verify == "all":
        return np.arange(n)
    spread = np.linspace(0, n - 1, min(SPREAD_FRAMES, n)).round().astype(int)
    ranked = np.concatenate([spread, risky_rows(course, placed)])
    _, first = np.unique(ranked, return_index=True)  # each row where it first comes in the ranking
    return np.sort(ranked[np.sort(first)[: max(CHECK_MIN, math.ceil(CHECK_SHARE * n))]])


def risky_rows(course, placed):
    """Rows Walker's own figures mark as risky, the riskiest first: the first and last frame; the
    frames where its model has a planted foot furthest off the ground, each foot moves fastest, the
    ground is steepest along and across the path, the weights and the body height change most; then
    each stance's first and last frame and the frame after it, where the lock lets the foot go, the
    fastest-moving foot's first."""
    n = len(course.frames)
    points = placed.points
    speed = np.linalg.norm(np.diff(points, axis=0, prepend=points[:1]), axis=2).reshape(n, 2, 2).max(axis=2)
    gap = np.abs(points[..., 2] - placed.ground_z).reshape(n, 2, 2).min(axis=2)
    w = course.weights
    change = np.abs(np.diff(w.fb, prepend=w.fb[0])) + np.abs(np.diff(w.lr, prepend=w.lr[0]))
    tops = [0, n - 1, np.argmax(np.where(placed.planted, gap, 0.0).max(axis=1)), *np.argmax(speed, axis=0)]
    tops += [
        np.argmax(np.abs(a))
        for a in (course.theta, course.phi, change, np.diff(placed.offset, prepend=placed.offset[0]))
    ]
    edges, how_fast = [], []
    for foot in range(2):
        for s, e in intervals(placed.planted[:, foot]):
            rows = [s, e] + ([e + 1] if e + 1 < n else [])
            edges += rows
            how_fast += [speed[r, foot] for r in rows]
    edges = np.array(edges, dtype=int)[np.argsort(-np.array(how_fast), kind="stable")]
    return np.concatenate([np.array(tops, dtype=int), edges])


def grounding(job, course, placed):
    """Blender's own evaluation of the baked Action on the frames checked_rows picks.

    A Playback: the frames, how far the support is from the surface on each as Blender plays it (the
    lowest contact point; in full mode the lowest point of each planted foot, where a foot is
    planted), and how far Blender puts any contact point from where Walker's pipeline put it, which
    catches whatever the numpy pipeline does not model the way Blender plays it.
    """
    verify = job.settings.verify
    if job.driven is not None and job.settings.simplify is not None:
        verify = "all"  # only Blender shows where a driven rig's simplified keys put the feet: on every frame
    rows, planted = checked_rows(course, placed, verify), placed.held
    points = [(job.rig.names[b], end) for b, end in (job.contacts[r] for r in CONTACT_ROLES)]
    if job.driven is not None:
        points = deform_points(job.armature, job.rig, job.driven.drive.deform, points)
    pts = read.evaluated_points(job.armature, points, course.frames[rows])
    under, _, hit = job.ground.cast(pts[..., :2].reshape(-1, 2), normals=False)
    gap = np.where(hit, pts[..., 2].ravel() - under[:, 2], np.inf).reshape(pts.shape[:2])
    error = np.abs(gap.min(axis=1))
    if planted is not None:
        feet = np.where(planted[rows], np.abs(gap.reshape(len(rows), 2, 2).min(axis=2)), 0.0)
        error = np.where(planted[rows].any(axis=1), feet.max(axis=1), error)
    model = np.linalg.norm(pts - placed.points[rows], axis=2).max(axis=1)
    return Playback(verify, course.frames[rows], error, model)
