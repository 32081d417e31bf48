"""A walk cycle from a take: one gait cycle cut from a steady, straight stretch of a long take (or the
frames given), turned onto the rig's forward axis with its root travel kept along it, its loop seam
blended, and written as a cyclic Action ready to be a base walk (docs/method.md, *A walk cycle from a
take*)."""

from dataclasses import dataclass

import bpy
import numpy as np

from ..blender import read, takes
from ..core import names
from ..core import takes as cuts
from ..core.errors import WalkerError
from ..core.feet.channels import rotation_prop
from ..core.fk import armature_matrices, basis_matrices, bone_point, parent_transform
from ..core.grounding import CONTACT_ROLES
from ..core.pose import Layout
from ..core.rotations import matrix_to_euler, matrix_to_quat, quat_to_axis_angle, rotation_about_z
from .cycles import CYCLIC_TOLERANCE
from .job import _tilt, channel_layout, find_contacts, travel_root, upright_of


@dataclass
class Cycle:
    """The walk cycle made: its Action, the take's frames it was cut from, and its figures."""

    action: object
    frames: tuple  # (first, last) frame of the take: two left strikes, or the frames given
    speed: float  # m/s: the root's travel over the cycle
    seam_jump: float  # metres: the largest distance a bone's head or tail jumped at the seam, before the blend

    @property
    def length(self):
        """Frames keyed, the last the first again."""
        return self.frames[1] - self.frames[0] + 1


@dataclass
class Take:
    """A take read on its frames: the rig, its channels' layout and pose, and the FK of its feet and root."""

    rig: object
    layout: Layout
    frames: np.ndarray  # the take's whole frames read
    pose: np.ndarray  # (frames, width)
    contact: list  # the heel and toe points, CONTACT_ROLES order: (bone index, "head" | "tail")
    root: int  # the bone that carries the take's travel
    mats: dict  # bone -> (frames, 4, 4) armature-space pose matrices of the feet's chains


def make_cycle(ob, take, name=None, frames=None, forward_axis="-Y", contacts=None, replace=False, scene=None):
    """Cut a walk cycle out of Action `take` of armature `ob` into a new Action `name` (default
    '<take>_cycle'): between the given (first, last) `frames`, or found in the take. Nothing is
    written unless every check passes."""
    scene = scene or bpy.context.scene
    read.check_object(ob, "ARMATURE", "armature")
    name = name or f"{take.name}_cycle"
    takes.check_name(name, take, replace)
    upright = upright_of(ob, _tilt(ob, forward_axis))
    tk = read_take(ob, take, frames, contacts, upright)
    fps = scene.render.fps / scene.render.fps_base
    head = tk.mats[tk.root][:, :3, 3] @ upright.T
    a, b = (0, len(tk.frames) - 1) if frames else _find_cycle(take, tk, upright, head, fps)
    turned, travel = _turned(tk, head[a : b + 1], upright, a, b)
    jump = _seam_jump(tk, turned, upright, travel)
    drift = np.zeros(tk.layout.width)
    loc = tk.layout.slices[(tk.rig.names[tk.root], "location")]
    drift[loc] = np.linalg.inv(upright @ _placing(tk, a)[1][0, :3, :3]) @ np.array([travel, 0.0, 0.0])
    blended = cuts.seam_blend(turned, drift, tk.layout.columns("rotation_quaternion"))
    action = _write(ob, name, tk.layout, blended, drift)
    return Cycle(action, (int(tk.frames[a]), int(tk.frames[b])), travel * fps / (b - a), jump)


def read_take(ob, take, frames, contacts, upright):
    """The take checked and read on its keyed frames, or the (first, last) `frames` given."""
    curves = takes.take_curves(ob, take)
    span = takes.keyed_frames(curves)
    _check_frames(take, span, frames)
    rig = read.rig(ob)
    _, points = find_contacts(ob, rig, contacts, curves, frames or span, upright)
    # a sole point is found from a walk cycle's stance, which the take's is not yet: its bone's head
    # (the ankle, the ball) stands in for it to find the foot strikes
    contact = [(rig.index(b), "head" if end == names.SOLE else end) for b, end in (points[r] for r in CONTACT_ROLES)]
    root = _root(ob, take, rig, curves, contact)
    read.check_chain(ob, rig, [b for b, _ in contact])  # the feet found as Blender plays the take
    turn = (rig.names[root], rotation_prop(rig.modes[root]))  # keyed by the cut even where the take does not
    fill = {turn: rig.current[turn[1]][root]}  # what Blender plays where the take keys no rotation
    groups = {(b, p) for b, p, _ in curves} | {turn}
    layout = channel_layout(rig, groups, fill)
    taken = np.arange(span[0], span[1] + 1) if frames is None else np.arange(frames[0], frames[1] + 1)
    pose, _ = layout.assemble(takes.sample(curves, taken.astype(float)), len(taken))
    mats = armature_matrices(rig, layout, pose, [b for b, _ in contact] + [root])
    return Take(rig, layout, taken, pose, contact, root, mats)


def _check_frames(take, span, frames):
    """Refuse given frames outside the take's keys, or not a span of at least two frames."""
    if frames is None:
        return
    for option, f in zip(("--frame-start", "--frame-end"), frames):
        if not span[0] <= f <= span[1]:
            raise WalkerError(
                f"{option} {f} is outside take '{take.name}', keyed over frames {span[0]}-{span[1]}; "
                f"give frames within it"
            )
    if frames[1] - frames[0] < 2:
        raise WalkerError(
            f"--frame-start {frames[0]} and --frame-end {frames[1]} leave no walk cycle; give a cycle's "
            f"frames, from one left-foot strike to the next"
        )


def _root(ob, take, rig, curves, contact):
    """The bone that carries the take's travel: the topmost over both feet whose location is keyed."""
    root = travel_root(rig, contact, {(c[0], c[1]) for c in curves})
    if root is None:
        raise WalkerError(
            f"take '{take.name}' keys the location of no bone over both feet of armature '{ob.name}', so "
            f"it carries no travel to find a walk in; key its root's location (an in-place cycle is a "
            f"walk already)"
        )
    return root


def _find_cycle(take, tk, upright, head, fps):
    """(first, last) index into the take's frames of its steadiest cycle, left strike to left strike."""
    feet = np.stack([bone_point(tk.rig, tk.mats, *point) for point in tk.contact], 1) @ upright.T
    down = cuts.planted(feet.reshape(len(tk.frames), 2, 2, 3), fps)
    left = cuts.strikes(down[:, 0])
    where = f"take '{take.name}' (frames {tk.frames[0]}-{tk.frames[-1]})"
    if len(left) < 4:
        raise WalkerError(
            f"{where} is too short to find a walk cycle in: its left foot lands {len(left)} time(s), and "
            f"Walker needs 4 (a steady cycle and one either side); give a longer take, or the cycle's "
            f"frames with --frame-start and --frame-end"
        )
    found = cuts.steady_cycle(head, left, fps)
    if found is None:
        raise WalkerError(
            f"{where} has no steady, straight stretch of walking: no cycle between left-foot strikes "
            f"walks faster than {cuts.WALK_SPEED} m/s with the cycles either side at its speed and heading; "
            f"give the cycle's frames with --frame-start and --frame-end"
        )
    return found


def _placing(tk, a, b=None):
    """(rotscale, loc): the matrices that place the root's basis in armature space on frames a .. b
    (frame a alone by default), each (frames, 4, 4): `loc` carries its location channels."""
    p = int(tk.rig.parents[tk.root])
    frames = slice(a, a + 1 if b is None else b + 1)
    rotscale, loc = parent_transform(tk.rig, tk.root, tk.mats[p][frames] if p >= 0 else None)
    n = frames.stop - frames.start
    return np.broadcast_to(rotscale, (n, 4, 4)), np.broadcast_to(loc, (n, 4, 4))


def _turned(tk, head, upright, a, b):
    """The cut's channels with the character turned about the vertical so its root travels along the
    forward axis, and set over the armature's origin (its root's horizontal wander about a steady
    travel averages zero); and that travel, metres per cycle. `head`: the root's, upright frame."""
    cut = tk.pose[a : b + 1]
    turn = rotation_about_z(cuts.heading_turn(head))
    spin = np.linalg.inv(upright) @ turn @ upright  # the same turn in armature space
    travel = float(np.linalg.norm(head[-1, :2] - head[0, :2]))
    moved = head @ turn.T
    steady = np.outer(np.arange(len(cut)) / (len(cut) - 1), [travel, 0.0, 0.0])
    centre = (moved - steady)[:-1].mean(axis=0) * np.array([1.0, 1.0, 0.0])
    target = (moved - centre) @ np.linalg.inv(upright).T  # the root's new head, armature space
    rotscale, loc = _placing(tk, a, b)
    basis = basis_matrices(tk.rig, tk.layout, cut, tk.root)
    rot = np.linalg.inv(rotscale[:, :3, :3]) @ spin @ rotscale[:, :3, :3] @ basis[:, :3, :3]
    rot /= np.linalg.norm(rot, axis=-2, keepdims=True)  # the channels' scale is kept as keyed
    out = cut.copy()
    name, mode = tk.rig.names[tk.root], tk.rig.modes[tk.root]
    out[:, tk.layout.slices[(name, "location")]] = (
        np.linalg.inv(loc[:, :3, :3]) @ (target - loc[:, :3, 3])[..., None]
    )[..., 0]
    prop = rotation_prop(mode)
    sl = tk.layout.slices[(name, prop)]
    if prop == "rotation_quaternion":
        q = matrix_to_quat(rot)
        out[:, sl] = np.where(np.sum(q * cut[:, sl], axis=1, keepdims=True) < 0, -q, q)  # keep the keys' sign
    elif prop == "rotation_axis_angle":
        out[:, sl] = quat_to_axis_angle(matrix_to_quat(rot))
    else:
        out[:, sl] = np.unwrap(matrix_to_euler(rot, mode), axis=0)
    return out, travel


def _seam_jump(tk, turned, upright, travel):
    """The largest distance (metres) between any bone's head or tail on the cut's last frame and its
    first, the root's travel taken out: the jump the seam blend closes."""
    ends = armature_matrices(tk.rig, tk.layout, turned[[0, -1]], list(range(len(tk.rig.names))))
    far = 0.0
    for b in ends:
        for end in ("head", "tail"):
            first, last = bone_point(tk.rig, ends, b, end) @ upright.T
            far = max(far, float(np.linalg.norm(last - first - [travel, 0.0, 0.0])))
    return far


def _write(ob, name, layout, values, drift):
    """The cycle's channels written as Action `name` (replacing the file's own of that name), once
    Blender plays it cyclic: every channel's last frame its first, but for the root's travel, within
    CYCLIC_TOLERANCE."""
    channels, travel = {}, {}
    for (bone, prop), sl in layout.slices.items():
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'
        for i in range(sl.stop - sl.start):
            channels[(path, i, bone)] = values[:, sl.start + i]
            travel[(path, i)] = drift[sl.start + i]
    n = len(values)

    def check(curves):
        for (path, i), fc in curves.items():
            gap = abs(fc.evaluate(n) - fc.evaluate(1) - travel[(path, i)])
            if not gap <= CYCLIC_TOLERANCE:
                raise WalkerError(
                    f"Blender plays the new Action '{name}' with its last frame {n} off its first in "
                    f"{path}[{i}] by {gap:.3g}; nothing was written"
                )

    return takes.write_cycle(ob, name, channels, n, check)
