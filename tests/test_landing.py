"""A foot that lands still travelling, as captured feet do (tests/mocap.py's take with its swing's
forward travel running into the strike): the stance lock's ease-in brings it to rest on its landing
spot, not moving at the walk's speed until the strike frame and stopping dead there; and a foot the
walk still holds up over its ground at its strike comes down onto the ground as the walk brings it
down, not dropped the rest of the way on the strike frame. Baked on the bumpy course, every frame
played by Blender and measured by the test's own code."""

import bpy
import mocap
import numpy as np
import pytest
from evaluate import contact_points, gaps

from walker_addon.blender import actions
from walker_addon.core.feet import lock
from walker_addon.core.runs import intervals
from walker_addon.pipeline import Settings, bake

LANDING_SPEED = 0.3  # m/s: the fastest a heel may still move over the frame it lands on
HELD_SPEED = 0.01  # m/s: a landed heel stays on its spot (no slide after landing)
DROP = 1.3  # the largest one-frame fall onto a strike, against the walk's own largest one-frame fall


def test_a_foot_landing_at_speed_comes_to_rest_on_its_spot(clean_bpy):
    ob = mocap.import_bvh(mocap.bvh_text(mocap.walk_take(arrive=1.0)))
    terrain, path = mocap.course()
    result = bake(ob, terrain, path, {"flat": mocap.cut_walks(ob)["flat"]}, Settings(verify="all"))
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    heels = contact_points(ob, result.report["summary"]["contact_points"], frames)[:, ::2, :2]
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    speed = np.linalg.norm(np.diff(heels, axis=0), axis=-1) * fps  # (F - 1, 2): frame f to f + 1
    landings = [(s, j) for j in range(2) for s, _ in intervals(planted[:, j]) if s > 0]
    assert len(landings) >= 4
    into = np.array([speed[s - 1, j] for s, j in landings])
    after = np.array([speed[s : s + 2, j].max() for s, j in landings])
    assert into.max() < LANDING_SPEED, into  # 0.96-0.99 m/s on the walk's path, stopped dead on the strike
    assert after.max() < HELD_SPEED, after


def _lowest(heights):
    """(F, 2) each foot's lower contact point of (F, 4) heel/toe values."""
    return heights.reshape(len(heights), 2, 2).min(axis=2)


@pytest.mark.parametrize("roles", [("flat",), None])
def test_a_foot_comes_down_onto_its_strike_as_the_walk_brings_it_down(clean_bpy, roles):
    ob = mocap.import_bvh(mocap.bvh_text(mocap.walk_take()))
    walks = mocap.cut_walks(ob)
    terrain, path = mocap.course()
    chosen = {role: walks[role] for role in roles or walks}
    result = bake(ob, terrain, path, chosen, Settings(verify="all"))
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    contacts = result.report["summary"]["contact_points"]
    low = _lowest(gaps(ob, terrain, contacts, frames))
    strikes = [(s, j) for j in range(2) for s, _ in intervals(planted[:, j]) if s > 0]
    assert len(strikes) >= 4
    onto = np.array([low[s - 1, j] - low[s, j] for s, j in strikes])
    # The walk's own: its lowest point's largest fall in a frame as Blender plays it on its flat floor.
    actions.assign(ob, walks["flat"], actions.object_slot(walks["flat"], ob))
    own = _lowest(contact_points(ob, contacts, np.arange(1, mocap.CYCLE + 2))[..., 2])
    walk_fall = (own[:-1] - own[1:]).max()
    assert 0.02 < walk_fall < 0.03, walk_fall  # the take's heel comes down 20-30 mm a frame as it lands
    assert onto.max() < DROP * walk_fall, (
        onto,
        walk_fall,
    )  # 52 mm on old main: the 25 mm the walk has left at its strike dropped at once


def test_the_landing_eases_in_the_walks_height_at_its_strike():
    planted = np.array([1, 0, 0, 0, 0, 0, 1, 1, 0, 0, 1], dtype=bool)
    height = np.array([0.0, 0.09, 0.08, 0.06, 0.04, 0.03, 0.02, 0.0, 0.05, 0.03, -0.01])
    got = lock.landing(planted, height, 2)
    x = lock.smoothstep(np.array([1 / 3, 2 / 3]))
    assert np.allclose(got[[4, 5]], 0.02 * x)  # the two frames before the strike at 6 ease in its 2 cm
    assert np.all(got[[0, 1, 2, 3, 6, 7]] == 0)  # none while planted, nor further ahead of the strike
    assert np.all(got[[8, 9]] == 0)  # a walk under its ground at its strike has nothing to take off
