"""Pose channels as one (frames x columns) array, and the five-walk blend of docs/method.md."""

import functools

import numpy as np

from .rotations import axis_angle_to_quat, quat_to_axis_angle

ROLES = ("flat", "uphill", "downhill", "cross_left_high", "cross_right_high")
FLAT, UPHILL, DOWNHILL, LEFT_HIGH, RIGHT_HIGH = range(5)

PROPS = ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle", "scale")
DEFAULTS = {
    "location": (0.0, 0.0, 0.0),
    "rotation_quaternion": (1.0, 0.0, 0.0, 0.0),
    "rotation_euler": (0.0, 0.0, 0.0),
    "rotation_axis_angle": (0.0, 0.0, 1.0, 0.0),
    "scale": (1.0, 1.0, 1.0),
}


class Layout:
    """Columns of the pose array: each (bone, prop) group keyed in any walk, all its components."""

    def __init__(self, groups, fill=None):
        """`fill`: {(bone, prop): values} for groups no walk keys, which play those values throughout."""
        self.groups = list(groups)
        self.fill = fill or {}
        self.slices = {}
        start = 0
        for g in self.groups:
            n = len(DEFAULTS[g[1]])
            self.slices[g] = slice(start, start + n)
            start += n
        self.width = start

    def columns(self, prop):
        """(groups, components) column indices of every group of `prop`."""
        cols = [np.arange(s.start, s.stop) for (b, p), s in self.slices.items() if p == prop]
        return np.array(cols, dtype=int).reshape(len(cols), len(DEFAULTS[prop]))

    def defaults(self):
        if not self.groups:
            return np.zeros(0)
        return np.concatenate([self.fill.get(g, DEFAULTS[g[1]]) for g in self.groups])

    def assemble(self, channels, n):
        """An (n, width) array and a (width,) keyed mask from {(bone, prop, index): values}.

        Components are keyed one by one, as F-curves are; a rotation keyed in part counts as keyed
        whole, with the default for its missing components, since its components only mean
        something together.
        """
        out = np.tile(self.defaults(), (n, 1))
        has = np.zeros(self.width, dtype=bool)
        keyed = [(*self._columns[k], values) for k, values in channels.items() if k in self._columns]
        if keyed:
            columns, whole, values = zip(*keyed)
            out[:, columns] = np.transpose(values)  # one write: column by column costs more than the rest
            has[np.concatenate(whole)] = True
        return out, has

    @functools.cached_property
    def _columns(self):
        """{(bone, prop, index): (its column, the columns it counts as keyed)} for every component."""
        out = {}
        for (bone, prop), sl in self.slices.items():
            whole = prop in ("rotation_quaternion", "rotation_axis_angle")
            for i in range(sl.stop - sl.start):
                out[(bone, prop, i)] = sl.start + i, np.arange(sl.start, sl.stop) if whole else [sl.start + i]
        return out


def align_hemispheres(samples, quat_cols):
    """Flip each walk's quaternions into the flat walk's hemisphere; samples is (5, n, width)."""
    if quat_cols.size:
        q = samples[:, :, quat_cols]
        flip = np.sum(q * q[:1], axis=-1) < 0
        samples[:, :, quat_cols] = np.where(flip[..., None], -q, q)


def blend(samples, has, w_fb, w_lr, uphill, left_high):
    """docs/method.md eq. 2-3 for every column at once.

    samples: (5, frames, width) in ROLES order, already sampled at each frame's phase.
    has: (5, width) keyed masks. A walk that does not key a column leaves it to the walks below it,
    as an NLA Replace strip does; a column the flat walk lacks starts from the default value.
    """
    up, left = uphill[:, None], left_high[:, None]
    wl = w_lr[:, None] * np.where(left, has[LEFT_HIGH], has[RIGHT_HIGH])
    a_lr = np.where(left, samples[LEFT_HIGH], samples[RIGHT_HIGH]) * wl + samples[FLAT] * (1 - wl)
    wf = w_fb[:, None] * np.where(up, has[UPHILL], has[DOWNHILL])
    return np.where(up, samples[UPHILL], samples[DOWNHILL]) * wf + a_lr * (1 - wf)


def _aligned(samples, layout):
    """A copy of (5, n, width) samples with axis-angle turned into quaternions and every quaternion
    in the flat walk's hemisphere; the quaternion and axis-angle columns."""
    samples = samples.copy()
    aa = layout.columns("rotation_axis_angle")
    if aa.size:
        samples[:, :, aa] = axis_angle_to_quat(samples[:, :, aa])
    quats = np.concatenate([layout.columns("rotation_quaternion"), aa])
    align_hemispheres(samples, quats)
    return samples, quats, aa


def _finish(pose, quats, aa):
    """Normalise the blended quaternions and turn axis-angle columns back, in place."""
    if quats.size:
        q = pose[:, quats]
        pose[:, quats] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    if aa.size:
        pose[:, aa] = quat_to_axis_angle(pose[:, aa])
    return pose


def blend_pose(samples, has, layout, w_fb, w_lr, uphill, left_high):
    """The blended pose (frames, width): linear columns as they are, rotations per docs/method.md; the
    bake uses blend_pose_at, and the tests this, its plain form, as the reference."""
    samples, quats, aa = _aligned(samples, layout)
    return _finish(blend(samples, has, w_fb, w_lr, uphill, left_high), quats, aa)


CHUNK = 256  # frames blended at a time by blend_pose_at: small enough for the CPU cache


def blend_pose_at(samples, index, has, layout, w_fb, w_lr, uphill, left_high, chunk=CHUNK, frac=None):
    """blend_pose of samples[:, index] without building that (5, frames, width) array: `samples` are
    the walks at each distinct phase, `index` (frames,) each frame's phase. The hemisphere alignment
    (per sample) is done once per phase and the blend CHUNK frames at a time; the result is the same,
    kept in float32: Blender keys it in that precision, and a long bake's pose is its largest array.
    With `frac` (frames,), each frame's samples are interpolated linearly from phase `index` toward
    the next one, by that fraction."""
    samples, quats, aa = _aligned(samples, layout)
    n_phases, width = samples.shape[1:]
    rows = samples.reshape(-1, width)  # walk k at phase p is row k * n_phases + p
    index = np.asarray(index).ravel()
    pose = np.empty((len(index), width), dtype=np.float32)  # the precision Blender keys it in
    for a in range(0, len(index), chunk):
        b = min(a + chunk, len(index))
        at, part = index[a:b], None if frac is None else frac[a:b, None]

        def walk(k, at=at, part=part):  # each frame's samples of walk k (chunk,)
            row = rows[k * n_phases + at]
            return row if part is None else row + (rows[k * n_phases + at + 1] - row) * part

        side = np.where(left_high[a:b], LEFT_HIGH, RIGHT_HIGH)  # blend()'s np.where choices, as rows
        along = np.where(uphill[a:b], UPHILL, DOWNHILL)
        wl = w_lr[a:b, None] * has[side]
        a_lr = walk(side) * wl + walk(FLAT) * (1 - wl)
        wf = w_fb[a:b, None] * has[along]
        pose[a:b] = _finish(walk(along) * wf + a_lr * (1 - wf), quats, aa)
    return pose
