"""The motion stages: the blended pose on every frame (docs/method.md eq. 2-3), the paper's grounding
of it (§3.1), and full mode's feet on top."""

import math
from dataclasses import dataclass

import numpy as np

from ..core import quality
from ..core.errors import WalkerError, frame_ranges
from ..core.feet import plant
from ..core.grounding import ground_offsets
from ..core.pose import blend_pose_at
from ..core.rotations import rotation_about_z, unit

UP = np.array([0, 0, 1.0])
PHASES_PER_FRAME = 4  # the walks sampled this finely for a bake at a paced --speed


@dataclass
class Grounded:
    """The paper's grounding of the blended pose, with what the feet stage builds on."""

    body: plant.Body  # the object's rotation and route position per frame
    yaw: np.ndarray  # (F,) the heading's angle
    points: np.ndarray  # (F, 4, 3) world heel and toe points with the body at height 0
    ground_z: np.ndarray  # (F, 4) the terrain's height under them
    offset: np.ndarray  # (F,) the body height that lands the support point
    support: np.ndarray  # (F,) which contact point that is
    mats: dict | None  # the blended pose's armature-space matrices (FK)
    stance: plant.Stance  # the walks' contact phases, blended as the pose is


@dataclass
class Placed:
    """Where the bake puts the body and feet, and how well they sit."""

    pose: np.ndarray  # (F, width) the channels to key
    offset: np.ndarray  # (F,) the body height
    support: np.ndarray  # (F,) the contact point nearest the ground
    points: np.ndarray  # (F, 4, 3) the heel and toe points in the world
    ground_z: np.ndarray  # (F, 4) the terrain's height under them
    planted: np.ndarray  # (F, 2) the feet the blended walks plant
    figures: dict  # quality figures: "paper", and "full" in full mode
    ik: bool = False  # the leg IK puts the planted feet on the ground

    @property
    def held(self):
        """(F, 2) the feet Walker holds on the ground (full mode), else None."""
        return self.planted if "full" in self.figures else None


def blend(job, cycles, course, layout=None, samplers=None):
    """(F, width) the blended pose: every walk sampled once per distinct phase, blended per frame; at
    a paced --speed, whose phases fall anywhere, sampled PHASES_PER_FRAME times a frame of the cycle
    and interpolated linearly. In the job's own layout, the walks' drift (`cycles`) taken out, or in
    `layout` from `samplers` (job.sample) as they are."""
    phase_u, phase_idx = np.unique(np.round(course.phase, 9), return_inverse=True)
    frac, grid = None, int(math.ceil(PHASES_PER_FRAME * job.cycle))
    if course.paced:
        phase_idx = np.minimum(np.floor(course.phase * grid).astype(int), grid - 1)
        frac, phase_u = course.phase * grid - phase_idx, np.arange(grid + 1) / grid
    samples, has = job.sample(phase_u, layout, samplers)
    if layout is None:
        samples -= job.walk_phases(phase_u)[:, :, None] * cycles.drift[:, None, :]
    w = course.weights
    return blend_pose_at(samples, phase_idx, has, layout or job.layout, w.fb, w.lr, w.uphill, w.left_high, frac=frac)


def ground(job, cycles, course, pose):
    """The paper's grounding: the contact points in the world with the body at height 0, the ground
    under them and the body offset that lands the lowest of them; and each walk's contact phases,
    blended as its pose is."""
    yaw, w = course.yaw, course.weights
    body = plant.Body(rotation_about_z(yaw) @ job.upright, course.pos)
    up_pts, mats = job.contact_points(pose)
    points = _world(up_pts, yaw, course.pos)
    ground_z = _ground_under(job, points, course.frames)
    offset, support = ground_offsets(points, ground_z)
    at = np.round(course.phase * (cycles.contacts.shape[2] - 1)).astype(int)
    planted, flat, height = (w.blend(list(g[:, at])) for g in cycles.contacts)
    normal = np.stack([w.blend(cycles.normals[:, k]) for k in range(3)], axis=1)
    stance = plant.Stance(
        planted > 0.5, flat > 0.5, height, unit(np.einsum("fij,fj->fi", rotation_about_z(yaw), normal))
    )
    return Grounded(body, yaw, points, ground_z, offset, support, mats, stance)


def paper(job, course, pose, g):
    """The paper's placement: the body at the grounding's offset, the pose as blended."""
    points = g.points + UP * g.offset[:, None, None]
    figures = {
        "paper": _figures(
            job, course, points, g.ground_z, g.stance.planted, g.mats, g.offset, np.zeros((len(pose), 2), dtype=bool)
        )
    }
    return Placed(pose, g.offset, g.support, points, g.ground_z, g.stance.planted, figures)


def feet(job, course, g, placed):
    """Full mode on top of the paper's placement: the feet locked, aligned and reached by leg IK."""
    posed = plant.Posed(job.rig, job.layout, placed.pose, g.mats, job.legs, job.heel_corners())
    settings = job.settings
    clearance = settings.swing_clearance if settings.uses("swing_clearance") else 0.0
    pose, offset, hyper = plant.plant(
        posed, g.body, g.stance, g.points, g.ground_z, job.ground, settings.uses, job.fps, clearance
    )
    g.mats = posed.mats = None  # let the paper pose's matrices go before the planted pose's are worked out
    up_pts, mats = job.contact_points(pose)
    points = _world(up_pts, g.yaw, course.pos) + UP * offset[:, None, None]
    ground_z = _ground_under(job, points, course.frames)
    support = np.argmin(points[..., 2] - ground_z, axis=1)
    figures = {**placed.figures, "full": _figures(job, course, points, ground_z, g.stance.planted, mats, offset, hyper)}
    return Placed(pose, offset, support, points, ground_z, g.stance.planted, figures, job.settings.uses("foot_ik"))


def _figures(job, course, points, ground_z, planted, mats, offset, hyper):
    pelvis_z = (mats[_pelvis(job)][:, :3, 3] @ job.upright.T)[:, 2] + offset
    sole = _world(job.sole_rest(mats), course.yaw, course.pos) + UP * offset[:, None, None]
    under, _, _ = job.ground.cast(sole[..., :2].reshape(-1, 2), normals=False)
    sole_gap = sole[..., 2] - under[:, 2].reshape(sole.shape[:2])  # NaN where there is no ground
    balls = sole[:, :2]  # sole_rest's first two points are job.balls
    return quality.figures(points, ground_z, planted, job.fps, pelvis_z, hyper, balls, sole_gap)


def _world(up_pts, yaw, pos):
    """World points (F, k, 3) of upright-frame points turned by the heading and moved to the route."""
    cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack(
        [
            cos * up_pts[..., 0] - sin * up_pts[..., 1] + pos[:, :1],
            sin * up_pts[..., 0] + cos * up_pts[..., 1] + pos[:, 1:],
            up_pts[..., 2],
        ],
        axis=-1,
    )


def _ground_under(job, world, frames):
    """(F, k) terrain height under world points; an error names the frames with no ground there."""
    under, _, hit = job.ground.cast(world[..., :2].reshape(-1, 2), normals=False)
    hit = hit.reshape(world.shape[:2])
    if not hit.all():
        raise WalkerError(
            f"terrain '{job.ground.name}' has no ground under the feet at frames "
            f"{frame_ranges(frames[~hit.all(axis=1)])}; extend the terrain, keep the path inside it, "
            f"or pass --holes hold to walk on over the gaps"
        )
    return under[:, 2].reshape(world.shape[:2])


def _pelvis(job):
    """The deepest bone over both feet: the pelvis whose height the jerk figure follows."""
    shared = job.over_both_feet()
    return max(shared) if shared else job.contacts["left_heel"][0]
