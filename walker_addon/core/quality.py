"""Quality figures of a bake, measured against the terrain under each contact point (and, for the
penetration, every point of the sole), in millimetres."""

import numpy as np

CONTACT_HEIGHT = 0.05  # GMD: a foot is in contact within 5 cm of the ground on two consecutive frames
SKATE_SPEED = 0.5  # GMD: m/s of horizontal speed above which a foot in contact skates
SKATE_WINDOW = 5  # frames
# Drift follows a contact point while it rests on the ground: within TOUCHING (the penetration
# tolerance) of its lowest in the stance, if that lowest is within RESTING (the float target) of the
# ground. A foot hovering a few millimetres while it slides counts; a heel lifting off does not.
TOUCHING = 0.002  # metres
RESTING = 0.005  # metres


def _mm(value):
    return round(float(value) * 1000, 3)


def _height_over(balls, points, ground_z):
    """(F, 2) height of each ball over the ground, taken as the line from the ground under the heel
    to the ground under the toe (the ball lies between them), so that it costs no ray."""
    heel, toe = points[:, 0::2, :2], points[:, 1::2, :2]
    along = toe - heel
    u = np.sum((balls[..., :2] - heel) * along, axis=-1) / np.maximum(np.sum(along * along, axis=-1), 1e-12)
    u = np.clip(u, 0.0, 1.0)
    return balls[..., 2] - (ground_z[:, 0::2] + u * (ground_z[:, 1::2] - ground_z[:, 0::2]))


def _drifts(gap, points, planted):
    """(stances,) how far one foot's contact points (gap (F, 2), points (F, 2, 3)) drift over each of its
    stances (`planted` (F,)), the farther of the two: from where a point first rests to where it rests
    after, while it rests (within TOUCHING of its lowest in the stance, that lowest within RESTING of
    the ground). All stances at once, by their runs of frames."""
    frames = np.flatnonzero(planted)
    if not len(frames):
        return np.zeros(0)
    begins = np.diff(frames, prepend=-2) > 1  # a stance's first frame
    starts, stance = np.flatnonzero(begins), np.cumsum(begins) - 1
    g, xy = gap[frames], points[frames, :, :2]
    lowest = np.maximum(np.minimum.reduceat(g, starts), 0.0)
    with np.errstate(invalid="ignore"):  # a stance over no ground at all: inf - inf, not resting
        resting = (g - lowest[stance] < TOUCHING) & (lowest[stance] <= RESTING)
    at = np.arange(len(frames))[:, None]
    first = np.minimum.reduceat(np.where(resting, at, len(frames)), starts)  # each point's first rest
    d = xy - xy[np.minimum(first, len(frames) - 1)[stance], [0, 1]]
    far = np.where(resting, np.sqrt(np.add.reduce(d * d, axis=-1)), 0.0)
    worst = np.where(np.add.reduceat(resting, starts, dtype=int) > 1, np.maximum.reduceat(far, starts), 0.0)
    return worst.max(axis=1)


def figures(points, ground_z, planted, fps, pelvis_z, hyperextended, balls, sole_gap=None):
    """The report's quality figures.

    points: (F, 4, 3) world heel/toe points (left heel, left toe, right heel, right toe);
    ground_z: (F, 4) terrain height under each; planted: (F, 2) bool per foot; pelvis_z: (F,) world
    height of the pelvis; hyperextended: (F, 2) bool per leg; balls: (F, 2, 3) world ball of each
    foot, the joint whose height and speed GMD's skating ratio follows; sole_gap: (F, k) height over
    the terrain of the soles' other points (the balls, the heels' other corners; NaN over no ground),
    which the penetration counts too.
    """
    n = len(points)
    gap = points[..., 2] - ground_z
    foot_gap = gap.reshape(n, 2, 2).min(axis=2)
    stance_gap = np.maximum(foot_gap[planted], 0.0)

    drifts = np.concatenate(
        [_drifts(gap[:, 2 * j : 2 * j + 2], points[:, 2 * j : 2 * j + 2], planted[:, j]) for j in range(2)]
    )

    speed = np.zeros((n, 2))
    speed[1:] = np.linalg.norm(np.diff(balls[..., :2], axis=0), axis=2) * fps
    kernel = np.ones(SKATE_WINDOW) / SKATE_WINDOW
    window = np.stack(
        [np.convolve(np.pad(speed[:, j], SKATE_WINDOW // 2, mode="edge"), kernel, mode="valid") for j in range(2)],
        axis=1,
    )
    low = _height_over(balls, points, ground_z) < CONTACT_HEIGHT
    contact = low & np.vstack([low[1:], low[-1:]])
    skating = (contact & (speed > SKATE_SPEED) & (window > SKATE_SPEED)).any(axis=1)

    jerk = np.diff(pelvis_z, 3) * fps**3 if n > 3 else np.zeros(1)
    deepest = gap.min() if sole_gap is None else min(gap.min(), np.nanmin(sole_gap, initial=np.inf))
    return {
        "penetration_max_mm": _mm(max(0.0, -deepest)),
        "stance_float_max_mm": _mm(stance_gap.max()) if stance_gap.size else 0.0,
        "stance_float_median_mm": _mm(np.median(stance_gap)) if stance_gap.size else 0.0,
        "stance_drift_max_mm": _mm(drifts.max()) if len(drifts) else 0.0,
        "stance_drift_median_mm": _mm(np.median(drifts)) if len(drifts) else 0.0,
        "stances": len(drifts),
        "hover_median_mm": _mm(np.median(gap.min(axis=1))),  # the lowest contact point, over every frame
        "skating_ratio": round(float(skating.mean()), 4),
        "knee_hyperextension_frames": int(hyperextended.any(axis=1).sum()),
        "pelvis_jerk_max_m_s3": round(float(np.abs(jerk).max()), 2),
        "pelvis_jerk_rms_m_s3": round(float(np.sqrt(np.mean(jerk**2))), 2),
    }
