"""The course stage: where the walker is on each frame, the ground under it and its slopes (θ, φ,
from the footprint unless smoothing is off), checked for frames the walker cannot walk."""

import math

import numpy as np

from ..blender import read
from ..core import course, gait, holes
from ..core.course import STEEP, steepest
from ..core.errors import WalkerError, frame_ranges
from ..core.slopes import slopes
from . import checks

MAX_FRAMES = 1_000_000  # a bake of this many frames or more is refused
UP = (0.0, 0.0, 1.0)


def plan_course(job, cycles):
    """The bake's Course, one sample a frame, with the route's grid beside it."""
    settings = job.settings
    if settings.holes == "hold":
        job.ground = holes.HeldGround(job.ground, course.along(job.route, job.ground), job.route.name)
    n_max = _frames_at_most(job)
    step = settings.speed / job.fps if settings.speed else None
    window = _window(settings, cycles.strides)
    _refuse_too_long(job.route.length / (step if step else max(cycles.strides) / job.cycle), n_max)
    grid = _grid(job, cycles, step, window, n_max)
    s = course.arc_lengths(
        job.route, grid, cycles.strides, job.cycle, step, min(n_max or MAX_FRAMES + 1, MAX_FRAMES + 1)
    )
    _refuse_too_long(len(s), None)
    frames = job.f0 + np.arange(len(s))
    _refuse_past_blender(job, frames)
    read.check_still_terrain(job.terrain, frames)
    if n_max is not None and len(s) < n_max:
        job.warnings.append(
            f"the walker reaches the end of path '{job.route.name}' at frame "
            f"{frames[-1]}, before frame {settings.frame_end}"
        )
    c = course.sample(job.route, job.ground, s, job.left_out)
    c.frames, c.grid = frames, grid
    checks.refuse_far(job, c)
    if window is not None:
        c = c.with_slopes(*course.footprint_slopes(grid, s, c.heading, window))
    _check_ground(job, c)
    c.phase, c.paced = _phases(job, cycles, c, step)
    return c


def _frames_at_most(job):
    """The most frames --frame-end allows, or None."""
    end = job.settings.frame_end
    if end is None:
        return None
    if end < job.f0:
        raise WalkerError(f"the frame range {job.f0}-{end} is empty or reversed; give an end after the start")
    return end - job.f0 + 1


def _window(settings, strides):
    """The footprint's length along the path in metres (checked even when smoothing is off), or None
    without smoothing."""
    window = settings.smoothing_window or strides[0] or 1.0
    if window <= 0 or not math.isfinite(window):
        raise WalkerError(f"--smoothing-window {window} must be a positive number of metres")
    return window if settings.uses("smoothing") else None


def _grid(job, cycles, step, window, n_max):
    """The route every course.GRID metres, as far as the walker can get in n_max frames, with its
    slopes taken over the footprint; None where nothing needs it (a fixed speed, no smoothing)."""
    if step is not None and window is None:
        return None
    reach = None
    if n_max is not None:
        reach = (n_max * step if step else n_max * max(cycles.strides) / job.cycle) + 2 * course.GRID
        reach += window or 0.0  # the footprints at the grid's end and at the last frame's
    grid = course.along(job.route, job.ground, reach, job.left_out)
    if window is not None:
        grid = grid.with_slopes(*course.footprint_slopes(grid, grid.s, grid.heading, window))
    return grid


def _refuse_too_long(frames, n_max):
    """Refuse a bake of MAX_FRAMES or more before it is sampled (`frames` the path would take)."""
    if frames >= MAX_FRAMES and (n_max is None or n_max >= MAX_FRAMES):
        raise WalkerError(
            f"the bake would run {MAX_FRAMES:,} frames or more, and Walker bakes at most "
            f"{MAX_FRAMES - 1:,}; give a shorter path, a faster --speed or an earlier --frame-end"
        )


def _refuse_past_blender(job, frames):
    _, limit = read.playable_frames()
    if frames[-1] > limit:
        raise WalkerError(
            f"the bake would key frames {job.f0}-{frames[-1]}, past Blender's last frame {limit}; "
            f"give an earlier --frame-start or an earlier --frame-end"
        )


def _check_ground(job, c):
    """Warn of slopes past 45° and of held holes; refuse frames with no ground under the walker and
    cliffs."""
    if c.grid is None:  # a fixed speed without smoothing: the route's grid for the checks alone
        c.grid = course.along(job.route, job.ground, c.s[-1] + course.GRID, job.left_out)
    _warn_steep(job, c)
    where = f"terrain '{job.ground.name}' has no ground under path '{job.route.name}' at frames"
    if not c.hit.all():
        raise WalkerError(
            f"{where} {frame_ranges(c.frames[~c.hit])}; fill the holes, keep the path over "
            f"the terrain, or pass --holes hold to walk on over them"
        )
    if job.settings.holes == "hold" and job.ground.holes(c.pos).any():
        job.warnings.append(
            f"{where} {frame_ranges(c.frames[job.ground.holes(c.pos)])}: the walker holds the "
            f"last ground before them (--holes hold)"
        )
    checks.cliffs(job, c)


def _warn_steep(job, c):
    """Warn of frames whose weights clamp at slopes past STEEP, and of ground past it under the path
    that the frames' slopes leave below it: a stretch between two frames' samples, or one the footprint
    averages away. The route's grid, every course.GRID metres, finds it."""
    walked = steepest(c.theta, c.phi)
    clamped = walked > STEEP
    if clamped.any():
        job.warnings.append(
            f"slopes past {STEEP:g}° at frames {frame_ranges(c.frames[clamped])}: the weights are clamped to 1"
        )
    grid = c.grid
    ground = np.where(grid.hit, steepest(*slopes(grid.heading, np.where(grid.hit[:, None], grid.normal, UP))), 0.0)
    on = (ground > STEEP) & (grid.s <= c.s[-1])
    at = np.zeros(len(c.frames), dtype=bool)
    at[np.clip(np.searchsorted(c.s, grid.s[on], side="right") - 1, 0, len(c.s) - 1)] = True  # the frame before
    averaged = at & ~clamped
    if averaged.any():
        job.warnings.append(
            f"slopes past {STEEP:g}° under path '{job.route.name}' near frames {frame_ranges(c.frames[averaged])} "
            f"({ground[on].max():.1f}° at most), too short a stretch for the walker's slopes there "
            f"({walked[averaged].max():.1f}° at most): the walks take it as a gentler slope; "
            f"smooth the terrain or route the path around it if the walk looks wrong there"
        )


def _phases(job, cycles, c, step):
    """(each frame's phase, whether paced): at the walks' own cadence when the walker keeps to their
    stride (or a walk shows none), else played faster or slower so the blended stride matches --speed."""
    if step is None or None in cycles.strides:
        return gait.phases(len(c.frames), job.cycle), False
    stride = c.weights.blend(cycles.strides)
    _refuse_unreachable_speed(job, stride * job.fps / job.cycle)
    return gait.paced_phases(step, stride), True


def _refuse_unreachable_speed(job, own):
    """Refuse a --speed the walks cannot reach within gait.PLAY_RATES, `own` (F,) being the speed
    (m/s) the blended walk covers at its own cadence on each frame; name the speeds they can."""
    slow, fast = gait.PLAY_RATES
    speed, lowest, highest = job.settings.speed, slow * own.max() * (1 - 1e-6), fast * own.min() * (1 + 1e-6)
    if lowest <= speed <= highest:
        return
    lowest, highest = math.ceil(lowest * 100) / 100, math.floor(highest * 100) / 100  # speeds that bake
    covered = f"--speed {lowest:.2f} to {highest:.2f} m/s" if lowest <= highest else "no single speed all along it"
    walk = f"{own.min():.2f}" + ("" if f"{own.min():.2f}" == f"{own.max():.2f}" else f" to {own.max():.2f}")
    raise WalkerError(
        f"--speed {speed:g} m/s is beyond what the walks can cover along path '{job.route.name}': at their own "
        f"cadence they walk {walk} m/s there, and Walker plays them at {slow:g}x to {fast:g}x their keyed rate, "
        f"which covers {covered}; or leave --speed out to match their stride"
    )
