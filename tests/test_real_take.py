"""The issue's targets on a real take (tests/real_take.py: a walk on LaFAN1's skeleton from the download cache that
scripts/fetch_mocap.sh fills; skipped with the reason when it is not there): walk cycles cut with
`cycle`, baked in full mode on a bumpy terrain along a curving path, every frame played by Blender and
measured by the test's own code."""

import os

import numpy as np
import pytest
import real_take

pytestmark = pytest.mark.skipif(not os.path.exists(real_take.TAKE), reason=real_take.MISSING)
SETUPS = {"five cycles as the five walks": 5, "one cycle as the flat walk alone": 1}
HELD = ("penetration_max_mm", "stance_float_median_mm", "stance_drift_median_mm", "hover_median_mm")


def bake_setup(count):
    ob = real_take.import_take()
    walks, _ = real_take.walks(ob, count)
    terrain, result = real_take.baked(ob, walks)
    assert len(walks) == count and not result.report["summary"]["warnings"]
    planted = np.array([r["planted"] for r in result.report["frames"]])
    assert planted.sum() > planted.size / 2  # the feet are planted on most frames: the figures are not vacuous
    return real_take.played(ob, terrain, result), result.report["summary"]["quality"]["full"]


@pytest.mark.parametrize("count", SETUPS.values(), ids=SETUPS.keys())
def test_a_real_take_bakes_with_its_feet_on_the_ground(clean_bpy, count):
    """Penetration, stance float and drift medians and hover within the targets (5 mm), Walker's report
    agreeing with the playback."""
    played, report = bake_setup(count)
    for figure in HELD:
        assert played[figure] <= real_take.TARGETS[figure], (figure, played)
    for figure in ("penetration_max_mm", "hover_median_mm"):
        assert abs(played[figure] - report[figure]) < 0.5, (figure, played, report)


FIVE_CYCLES_SKATE = pytest.mark.xfail(
    strict=True,
    reason="GMD counts a heel strike whose ball is under 5 cm as skating, its speed taken from the swing's last "
    "frame: with the swing clearance no swinging foot skates, but 7 of the right foot's 10 strikes land with "
    "the ball 48 mm up at 1.0-1.1 m/s, and one left strike (8 of 391 frames, 0.0205; benchmarks/mocap_targets.py)",
)


@pytest.mark.parametrize("count", [pytest.param(5, marks=FIVE_CYCLES_SKATE), 1], ids=list(SETUPS))
def test_a_real_take_skates_no_more_than_the_target(clean_bpy, count):
    played, _ = bake_setup(count)
    assert played["skating_ratio"] <= real_take.TARGETS["skating_ratio"], played


@pytest.mark.parametrize("count", SETUPS.values(), ids=SETUPS.keys())
def test_no_swinging_foot_of_a_real_take_skates(clean_bpy, count):
    """The swing clearance (the default) keeps every swinging foot's ball over GMD's 5 cm wherever it
    moves faster than 0.5 m/s; the take as captured passes it 26-47 mm over the ground at 3.5-3.8 m/s."""
    played, _ = bake_setup(count)
    assert played["swinging_skates"] == 0, played
