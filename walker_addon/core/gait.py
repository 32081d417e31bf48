"""The cycle: each frame's phase (docs/method.md), and each walk's stride from its own feet or root."""

import numpy as np

ROOT_MOTION_MIN = 0.01  # metres of forward root travel per cycle that mark a walk as not in place


PLAY_RATES = (0.7, 1.4)  # at a fixed --speed, the walks play at most this much slower or faster than keyed


def phases(n_frames, cycle_len):
    """Phase in [0, 1) of frames f0 .. f0 + n - 1: ((f - f0) mod L) / L."""
    return np.mod(np.arange(n_frames), cycle_len) / cycle_len


def paced_phases(step, stride):
    """Phase in [0, 1) of each frame at a fixed speed (docs/method.md eq. 9b): the walks play at the
    cadence that makes the blended stride (F,) cover `step` metres a frame, so a planted foot keeps
    up with the body; the cycles played by frame f are the sum of step / stride over the frames."""
    per_frame = step / stride
    return np.mod(np.r_[0.0, np.cumsum((per_frame[:-1] + per_frame[1:]) / 2)], 1.0)


def stride_grid(cycle_len):
    """Phases 0 .. 1 inclusive at about one per frame, for measuring a walk's stride."""
    return np.linspace(0.0, 1.0, max(int(round(cycle_len)), 8) + 1)


def stride(grid, contacts, root_head, forward):
    """Metres per cycle of one walk (None if its feet do not show one), and whether it has root motion.

    grid: (n,) phases from 0 to 1; contacts: (n, 4, 3) heel/toe points (left heel, left toe,
    right heel, right toe) in the upright rig frame; root_head: (n, 3) or None when no bone over
    both feet has its location keyed; forward: (3,) unit.
    A walk whose root travels forward over the cycle uses that travel; an in-place walk uses the
    backward speed of its lowest contact point (the support foot's heel or toe, whichever is on
    the ground as the foot rolls), as a median over the frames where it stays the same point.
    """
    travel = 0.0 if root_head is None else float((root_head[-1] - root_head[0]) @ forward)
    if travel > ROOT_MOTION_MIN:
        return travel, True
    n = len(grid)
    z = contacts[:, :, 2]
    lowest = np.argmin(z, axis=1)  # the contact point on the ground: heel or toe of the support foot
    along = contacts @ forward  # (n, 4)
    speed = -(along[1:, lowest[:-1]].diagonal() - along[np.arange(n - 1), lowest[:-1]]) / np.diff(grid)
    steady = lowest[:-1] == lowest[1:]  # not where the support passes to another point
    value = float(np.median(speed[steady])) if steady.any() else 0.0
    return (value if value > 1e-3 else None), False


# Each base walk's ground plane, as its normal in the upright rig frame with the rig facing +X
# (docs/method.md: the five walks are authored on flat ground and on 45° slopes).
WALK_NORMALS = (
    np.array(
        [
            (0.0, 0.0, 1.0),  # flat
            (-1.0, 0.0, 1.0),  # uphill: the ground rises ahead
            (1.0, 0.0, 1.0),  # downhill
            (0.0, -1.0, 1.0),  # across, the left side (+Y when facing +X) high
            (0.0, 1.0, 1.0),  # across, the right side high
        ]
    )
    / np.array([1.0, np.sqrt(2), np.sqrt(2), np.sqrt(2), np.sqrt(2)])[:, None]
)
# The same normals in the armature space of the demo rig, which faces -Y: the upright frame turned by
# -90° about Z, (x, y, z) -> (y, -x, z) (an exact permutation, so each is still a unit vector to the bit).
FACING_MINUS_Y = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
DEMO_WALK_NORMALS = WALK_NORMALS @ FACING_MINUS_Y.T

PLANTED_HEIGHT = 0.03  # metres above the walk's own ground at which a foot still counts as planted
FLAT_HEIGHT = 0.01  # metres: a planted foot is flat while both its heel and toe are this low


PLANE_PASSES = 3  # fits of a walk's ground plane, each through the resting points the last one finds
PLANE_SPREAD = 0.02  # metres (std): resting points closer together than this along or across tilt no plane
PLANE_OFF = 10.0  # degrees: a walk's stance plane this far off its slot's ground is the ground it was made
# on; nearer, the slot's ground is kept (a level walk's fit tilts a degree or two with the sole's shape)


def planted(grid, contacts, forward, drift, stride_value, slot_normal):
    """((n, 2) whether each foot is planted, whether it is flat, and how high its lowest point is over
    the walk's own ground, at each grid phase of one base walk; (2,) that ground under each foot; (3,)
    that ground's unit normal).

    drift: (3,) the root's travel over the cycle, taken out (zero for a walk in place). A foot is
    planted when its lowest point is near the walk's own ground (its height along the ground's normal
    over rest_height) and neither the foot nor that point moves forward relative to the ground: the
    height and speed of the heel and toe, as the issue asks. The ground is the one the walk's slot is
    for (`slot_normal`), unless the plane its planted feet rest on (stance_plane) is PLANE_OFF or more
    off it: a walk made on other ground than its slot's is measured over the ground it was made on.
    """
    pts = (contacts - grid[:, None, None] * drift).reshape(len(grid), 2, 2, 3)
    speed = np.gradient(pts @ forward, grid, axis=0)  # metres per cycle of each point, backward is negative
    normal = slot_normal
    for k in range(PLANE_PASSES):  # the first fit through every still phase, the next through those resting
        still, low, heights, _ = _rest(pts, speed, stride_value, normal)
        resting = still if k == 0 else still & (np.abs(heights.min(axis=2)) < PLANTED_HEIGHT)
        normal = stance_plane(np.take_along_axis(pts, low[..., None], axis=2)[:, :, 0][resting], slot_normal)
    if angle(normal, slot_normal) < PLANE_OFF:
        normal = slot_normal
    still, _, heights, ground = _rest(pts, speed, stride_value, normal)
    down = (heights.min(axis=2) < PLANTED_HEIGHT) & still
    return (down, down & (heights.max(axis=2) < FLAT_HEIGHT), heights.min(axis=2)), ground, normal


def _rest(pts, speed, stride_value, normal):
    """Over a walk's ground of unit normal (3,): the (n, 2) phases each foot is still, the index of its
    lowest point (n, 2, 1), the points' heights over the ground its feet rest at (n, 2, 2), and that
    ground under each foot (2,)."""
    heights = pts @ normal  # (n, 2 feet, heel and toe)
    low = np.argmin(heights, axis=2)[..., None]
    lowest = np.take_along_axis(speed, low, axis=2)[..., 0]
    # Still: the foot as a whole, or its lowest point, as a foot rolling onto its toes from a heel that rises
    still = np.minimum(speed.mean(axis=2), lowest) < 0.25 * (stride_value or 0.0)
    ground = rest_height(heights.min(axis=2), still)
    return still, low, heights - ground[None, :, None], ground


def stance_plane(points, fallback):
    """(3,) the unit normal (upward) of the least-squares plane z = a + b x + c y through a walk's
    resting points (k, 3), both feet over its cycle; `fallback` where they spread too little along or
    across (PLANE_SPREAD) to tilt a plane, as feet that never pass each other or stand in line."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    if len(points) < 3 or np.linalg.svd(xy, compute_uv=False)[-1] < PLANE_SPREAD * np.sqrt(len(points)):
        return fallback
    (b, c), *_ = np.linalg.lstsq(xy, points[:, 2] - points[:, 2].mean(), rcond=None)
    return np.array([-b, -c, 1.0]) / np.sqrt(1.0 + b * b + c * c)


def angle(a, b):
    """Degrees between two unit normals (3,)."""
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def tilt(normal):
    """Degrees a ground of unit normal (3,) is tilted from level."""
    return angle(normal, np.array([0.0, 0.0, 1.0]))


REST_QUANTILE = 25  # percent: a foot rests at the lower quartile of its lowest point's heights while still


def rest_height(lowest, still):
    """(2,) a walk's own ground under each foot: the height at which the foot rests when planted, the
    lower quartile over the frames it is still of its lowest point's height (lowest, still: (n, 2)):
    noise or a point dipping for a frame does not move it, as it would the lowest, and a foot that
    rocks in stance (a leg out of time with its body) rests where it comes down, which the median
    puts above; the foot's lowest height of the cycle where it is never still."""
    out = lowest.min(axis=0)
    for j in range(lowest.shape[1]):
        if still[:, j].any():
            out[j] = _percentile(lowest[still[:, j], j], REST_QUANTILE)
    return out


def _percentile(values, q):
    """np.percentile(values, q) of a 1-D array, worked out as numpy's default (linear) method does, to the
    bit, without its overhead (a hundred times this sort of a walk's few dozen phases)."""
    v = np.sort(values)
    if np.isnan(v[-1]):
        return np.nan
    at = (len(v) - 1) * (q / 100)
    if at >= len(v) - 1:  # at the last value numpy takes index -1, an interpolation weight past 1
        a = b = v[-1]
        t = at + 1
    else:
        a, b, t = v[int(at)], v[int(at) + 1], at - int(at)
    return b - (b - a) * (1 - t) if t >= 0.5 else a + (b - a) * t
