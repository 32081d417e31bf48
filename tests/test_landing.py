"""A foot that lands still travelling, as captured feet do (tests/mocap.py's take with its swing's
forward travel running into the strike): the stance lock's ease-in brings it to rest on its landing
spot, not moving at the walk's speed until the strike frame and stopping dead there. Baked on the bumpy
course, every frame played by Blender and measured by the test's own code."""

import bpy
import mocap
import numpy as np
from evaluate import contact_points

from walker_addon.core.runs import intervals
from walker_addon.pipeline import Settings, bake

LANDING_SPEED = 0.3  # m/s: the fastest a heel may still move over the frame it lands on
HELD_SPEED = 0.01  # m/s: a landed heel stays on its spot (no slide after landing)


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
