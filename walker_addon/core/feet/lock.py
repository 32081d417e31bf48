"""Stance locking: a planted foot held still in the world through its stance, rolling on its heel
and toe as the walk rolls it, the correction easing in and out."""

from dataclasses import dataclass

import numpy as np

from ..rotations import axis_angle_matrix, rotation_axis_angle, rotation_between
from ..runs import intervals, next_true
from . import toes

SETTLE = 0.5  # of the ease-in before a strike: the last part, over which a landing foot slows to rest


def ramps(mask, length):
    """(F,) weight 1 on planted frames, easing to 0 over `length` frames before and after each stance
    (smoothstep), so foot corrections blend in before contact and out into swing without a pop."""
    w = mask.astype(float)
    if length < 1:
        return w
    for s, e in intervals(mask):
        for frames, edge in ((np.arange(max(s - length, 0), s), s), (np.arange(e + 1, min(e + 1 + length, len(w))), e)):
            t = 1 - np.abs(frames - edge) / (length + 1)
            w[frames] = np.maximum(w[frames], smoothstep(t))
    return w


def landing(planted, height, length):
    """(F,) the walk's height over its own ground on each stance's first frame (height: (F,); 0 where
    it is under it), eased in over the `length` frames before it as `ramps` eases (to 1 at the strike),
    0 elsewhere. Taken off the swing's height, it brings the foot down onto the ground as the walk
    brings it: a foot the walk still holds up to gait.PLANTED_HEIGHT at its strike, which full mode
    puts on the ground there, would otherwise drop all of that in one frame."""
    n = len(planted)
    f = np.arange(n)
    strike = next_true(planted)  # the next stance's first frame
    x = smoothstep(np.clip(1 - (strike - f) / (length + 1), 0.0, 1.0))
    return np.where(~planted & (strike < n), np.maximum(height[np.minimum(strike, n - 1)], 0.0) * x, 0.0)


def _runs(mask, s, e):
    """The longest run of True in mask[s:e + 1], as absolute (start, end), or None."""
    runs = [(a + s, b + s) for a, b in intervals(mask[s : e + 1])]
    return max(runs, key=lambda r: r[1] - r[0]) if runs else None


def _spans(starts, ends):
    """(frames, owner) of the inclusive ranges starts[i]..ends[i] laid end to end (empty where
    ends[i] < starts[i]): every frame of every range, and which range it is of."""
    lengths = np.maximum(ends - starts + 1, 0)
    owner = np.repeat(np.arange(len(starts)), lengths)
    offset = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    return np.repeat(starts, lengths) + offset, owner


def smoothstep(x):
    return x * x * (3 - 2 * x)


def _place(d, t, points, ankle, frames, end):
    """World positions (N, 3) of points[frames, end] under the corrections of those frames."""
    return np.einsum("fij,fj->fi", d[frames], points[frames, end] - ankle[frames]) + ankle[frames] + t[frames]


@dataclass
class Stances:
    """One foot's stances, as index arrays (one entry a stance): first and last planted frame (s, e),
    the longest flat run within (fs, fe; a stance cut by the bake's start is flat from its first
    frame, one with none its first frame), the frames its correction eases in before it and out after
    it, and `unfinished`: the stance the bake's end cuts before its foot is flat."""

    s: np.ndarray
    e: np.ndarray
    fs: np.ndarray
    fe: np.ndarray
    into: np.ndarray
    out: np.ndarray
    unfinished: np.ndarray

    @classmethod
    def of(cls, planted, flat, release):
        stances = intervals(planted)
        if not stances:
            return None
        n = len(planted)
        s, e = (np.array(x) for x in zip(*stances))
        runs = [_runs(flat, a, b) for a, b in stances]
        fs, fe = (np.array(x) for x in zip(*[r or (a, a) for r, (a, _) in zip(runs, stances)]))
        last = np.arange(len(s)) == len(s) - 1
        into = np.minimum(release, np.where(np.arange(len(s)) > 0, (s - np.r_[0, e[:-1] + 1]) // 2, s))
        out = np.minimum(release, np.where(last, n - e - 1, (np.r_[s[1:], n] - e - 1) // 2))
        unfinished = last & (e == n - 1) & np.array([r is None for r in runs])
        return cls(s, e, fs, fe, into, out, unfinished)


def lock(points, ankle, rot, body, ground_z, planted, flat, release, settle, balls=None):
    """Corrections that hold one foot still in the world while it is planted: per frame a rotation
    D (F, 3, 3) about the animated ankle and a translation T (F, 3), so a foot point p goes to
    D (p - ankle) + ankle + T, and the foot's rotation to D rot; and the toe bone's bend (F, 3, 3) in
    the foot's own frame (None without `balls` (F, 3), the toe bone's head).

    points: (F, 2, 3) world heel and toe as animated; ankle: (F, 3); rot: (F, 3, 3) the foot's
    world rotation; body: (F, 3, 3) the body's; ground_z: (F, 2) the terrain under heel and toe.
    While the foot is flat (the longest flat run of each stance) it is held rigid, heel and toe, at
    the place and yaw it has on the run's first frame, turned onto the ground about its lowest end by
    `settle(frames (K,), pivots (K, 3))`, which gives sole.lay's turns, toe bends and gaps for them;
    the toe bent so through the stance, easing from the walk's at touch-down and back by toe-off.
    Before and after that it rolls as the walk rolls it relative to the body (not as the body turns
    along a curve), about the end that is lower (the heel as it lands, the toe as it leaves, but
    later where the flat foot could not reach the ground with both), that end held where it was. The
    correction eases in before touch-down and out into the swing over at most `release` frames (half
    the swing when it is shorter), so nothing pops. All stances are worked out at once.
    """
    n = len(ankle)
    d = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    t = np.zeros((n, 3))
    bend = np.broadcast_to(np.eye(3), (n, 3, 3)).copy() if balls is not None else None
    points = points.copy()
    st = Stances.of(planted, flat, release)
    if st is None:
        return d, t, bend
    # Every flat foot laid on the ground at once, about its lowest end.
    anchors = points[st.fs, np.argmin(points[st.fs, :, 2] - ground_z[st.fs], axis=1)]
    turns, axes, angles, gaps = settle(st.fs, anchors)
    # A stance the bake's end cuts before its foot is flat is not laid flat on its strike, which would
    # drop the toe in one frame and pitch it down over the swing before: it lands as the walk has it.
    u = st.unfinished
    turns[u], angles[u] = np.eye(3), 0.0
    gaps[u] = points[st.fs[u], :, 2] - ground_z[st.fs[u]]
    toe_up = np.nan_to_num(gaps[:, 1] - gaps[:, 0])  # how much higher the flat toe is off the ground than the heel
    placed = turns @ rot[st.fs]  # the flat foot's world rotation
    if balls is not None:
        f = _bend_toe(st, placed, axes, angles, bend)
        points[f, 1] = toes.bent(points[f, 1], balls[f], rot[f], bend[f])
    f, k = _spans(st.fs, st.fe)
    d[f] = placed[k] @ np.transpose(rot[f], (0, 2, 1))
    t[f] = (np.einsum("kij,kj->ki", turns, ankle[st.fs] - anchors) + anchors)[k] - ankle[f]
    _roll(st, points, ankle, rot, body, toe_up, d, t)
    _ease(st, ankle, d, t)
    return d, t, bend


def _bend_toe(st, placed, axes, angles, bend):
    """The toe's bend (in place), in the foot's frame, and the frames it spans: eased in from where
    the landing's correction starts to the flat foot, kept while it rolls off its toe (the toe stays
    on the ground as the foot turns about the same axis), eased out into the swing as the correction is."""
    s, e, fs, into, out = st.s, st.e, st.fs, st.into, st.out
    f, k = _spans(s - into, e + out)
    x = np.ones(len(f))
    x = np.where(f < fs[k], (f - s[k] + into[k] + 1) / (fs[k] - s[k] + into[k] + 1), x)
    x = np.where(f > e[k], (e[k] + out[k] + 1 - f) / (out[k] + 1), x)
    bend[f] = axis_angle_matrix(np.einsum("kji,kj->ki", placed, axes)[k], angles[k] * smoothstep(x))
    return f


def _roll(st, points, ankle, rot, body, toe_up, d, t):
    """Off the flat run (in place): the foot pitches and rolls as the walk rolls it relative to the
    body, but keeps its yaw (the swing of a swing-twist split about the body's vertical), about
    whichever end is on the ground, that end held still: before the run frames fs-1 down to s, after
    it fe+1 up to e."""
    fb, kb = _spans(st.s, st.fs - 1)
    fa, ka = _spans(st.fe + 1, st.e)
    f, k = np.r_[fb, fa], np.r_[kb, ka]
    edge = np.r_[st.fs[kb], st.fe[ka]]
    step = np.r_[np.ones(len(fb), int), -np.ones(len(fa), int)]  # toward the edge
    in_body = np.transpose(body[f], (0, 2, 1)) @ rot[f]
    edge_in_body = np.transpose(body[edge], (0, 2, 1)) @ rot[edge]
    rel = np.transpose(edge_in_body, (0, 2, 1)) @ in_body  # the foot's own turn since the edge, in its own frame
    vertical = edge_in_body[:, 2, :]  # the body's vertical in the foot's frame at the edge
    swing = rotation_between(vertical, np.einsum("fij,fj->fi", rel, vertical))
    d[f] = d[edge] @ rot[edge] @ swing @ np.transpose(rot[f], (0, 2, 1))

    # The end nearer the ground: the toe once the foot, turned, has its toe lower against its heel
    # than when flat by more than the flat toe was up (the ground as under the flat foot).
    def rise(frames):
        return np.einsum("fij,fj->fi", d[frames], points[frames, 1] - points[frames, 0])[:, 2]

    lower = (toe_up[k] + rise(f) - rise(st.fs)[k] < 0).astype(int)  # 1: the toe, 0: the heel
    _hold(f, edge, step, lower, 2 * k + (step < 0), points, ankle, d, t)


def _hold(f, edge, step, lower, run, points, ankle, d, t):
    """Each roll run (frames `f`, `run` its id) held, in order from its edge, at its lower end (in
    place); where the lower end changes, it is held from where it was on the frame before. The holds
    are worked out segment by segment: all runs' first segments, then their second ..."""
    order = np.lexsort((np.abs(f - edge), run))
    f, edge, step, lower, run = f[order], edge[order], step[order], lower[order], run[order]
    starts = np.r_[True, (run[1:] != run[:-1]) | (lower[1:] != lower[:-1])]
    first = np.r_[True, run[1:] != run[:-1]]
    segment = np.cumsum(starts) - np.maximum.accumulate(np.where(first, np.cumsum(starts), 0))
    begin = np.maximum.accumulate(np.where(starts, np.arange(len(f)), 0))
    source = np.where(segment == 0, edge, f[begin] + step[begin])  # the frame each hold is taken from
    for r in range(int(segment.max()) + 1 if len(f) else 0):
        m = segment == r
        held = _place(d, t, points, ankle, source[m], lower[m])
        t[f[m]] = held - ankle[f[m]] - np.einsum("fij,fj->fi", d[f[m]], points[f[m], lower[m]] - ankle[f[m]])


def _ease(st, ankle, d, t):
    """The correction eased in before touch-down and out into the swing (in place). Over the ease-in's
    last SETTLE, the walk's own travel toward the strike frame is taken out too, so a foot still
    travelling as it lands (as captured feet do) slows to rest on its spot, rather than moving at the
    walk's speed until the strike frame and stopping dead there (GMD counts that frame as skating)."""
    for frames, stance, edges, length, landing in (
        _spans(st.s - st.into, st.s - 1) + (st.s, st.into, True),
        _spans(st.e + 1, st.e + st.out) + (st.e, st.out, False),
    ):
        away = np.abs(frames - edges[stance])
        x = smoothstep(1 - away / (length[stance] + 1))
        axis, angle = rotation_axis_angle(d[edges])
        d[frames] = axis_angle_matrix(axis[stance], angle[stance] * x)
        t[frames] = t[edges][stance] * x[:, None]
        if landing:
            settle = smoothstep(np.clip(1 - away / (SETTLE * length[stance] + 1), 0.0, 1.0))
            t[frames] += (ankle[edges][stance] - ankle[frames]) * settle[:, None]
