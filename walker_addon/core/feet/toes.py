"""The toe bends at the ball where heel and toe stand on different slopes (a crest, a step's edge):
its bone turns about its head, in the foot's own frame, so that its tip meets the ground."""

import numpy as np

from ..rotations import unit

TOE_LIMIT = np.radians(45.0)  # the toe bends up or down from the walk's by at most this much


def bend_to(ball, tip, height):
    """World axes (N, 3) and angles (N,) that pitch each toe (ball to tip, (N, 3) each) about its
    ball so that its tip is at `height` (N,), by at most TOE_LIMIT; + raises the tip."""
    v = tip - ball
    pitch = np.arctan2(v[:, 2], np.linalg.norm(v[:, :2], axis=1))
    want = np.arcsin(np.clip((height - ball[:, 2]) / np.maximum(np.linalg.norm(v, axis=1), 1e-12), -1.0, 1.0))
    return unit(np.cross(v, [0.0, 0.0, 1.0])), np.clip(want - pitch, -TOE_LIMIT, TOE_LIMIT)


def bent(tips, balls, rot, bend):
    """Toe tips (F, 3) with each frame's toe turned about its ball by `bend` (F, 3, 3), a rotation in
    the foot's own frame (the foot's world rotation `rot` (F, 3, 3) maps it to the world)."""
    turn = rot @ bend @ np.transpose(rot, (0, 2, 1))
    return balls + np.einsum("fij,fj->fi", turn, tips - balls)


def lift_ball(ball, tip, ground_ball):
    """World axes (N, 3) and angles (N,) that turn each toe about its tip so that a ball under the
    ground (N,) comes up onto it, the foot following (as it rolls off its toe), by at most TOE_LIMIT;
    angle 0 where the ball is not under."""
    axis, angle = bend_to(tip, ball, ground_ball)
    return axis, np.where(ball[:, 2] < ground_ball, np.maximum(angle, 0.0), 0.0)
