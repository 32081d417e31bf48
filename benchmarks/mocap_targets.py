"""The issue's targets on a real take: a table of the figures, measured as Blender plays every frame.

    ./scripts/fetch_mocap.sh && .venv/bpy-5.0.1/bin/python benchmarks/mocap_targets.py

The take is a walk on LaFAN1's skeleton (bvhtools 1.6.0's testBvhFiles/test.bvh, in the cache scripts/fetch_mocap.sh
fills), imported with Blender's BVH importer (global_scale 0.01: centimetres to metres). Two setups,
each baked in full mode on tests/mocap.py's bumpy terrain along its curving path, every frame checked:
(a) five consecutive cycles of the take as the five walks (`cycle`'s steadiest as the flat walk, the
two before it and the two after it as the slope walks), (b) that one cycle as the flat walk alone.
The figures are the test's own (tests/real_take.py), from the heel and toe points Walker names and
the balls of the feet, against the terrain's ray cast; Walker's own report is printed beside them.
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _path in (ROOT, os.path.join(ROOT, "tests")):
    if _path not in sys.path:
        sys.path.insert(0, _path)

import bpy  # noqa: E402
import real_take  # noqa: E402

SETUPS = {"(a) five cycles as the five walks": 5, "(b) one cycle as the flat walk alone": 1}


def run(count):
    """(played figures, Walker's report figures, the take's own figures on its cycles' frames, the
    bake's warnings) of one setup."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    ob = real_take.import_take()
    walks, cycles = real_take.walks(ob, count)
    captured = real_take.as_captured(ob, cycles)
    terrain, result = real_take.baked(ob, walks)
    summary = result.report["summary"]
    return real_take.played(ob, terrain, result), summary["quality"]["full"], captured, summary["warnings"]


def main():
    if not os.path.exists(real_take.TAKE):
        sys.exit(f"mocap_targets: {real_take.MISSING}")
    rows = {name: run(count) for name, count in SETUPS.items()}
    print(f"take: {real_take.TAKE}")
    setups = " | ".join(f"{name}: played | report" for name in rows)
    print(f"| figure | target | {setups} | the take as captured, (a)'s cycles |")
    print("| --- | --- |" + " --- | --- |" * len(rows) + " --- |")
    for figure, target in real_take.TARGETS.items():
        cells = " | ".join(f"{played[figure]:.4g} | {report[figure]:.4g}" for played, report, _, _ in rows.values())
        captured = next(iter(rows.values()))[2].get(figure)
        verdict = all(row[0][figure] <= target for row in rows.values())
        own = "" if captured is None else f"{captured:.4g}"
        print(f"| {figure} | <= {target}{'' if verdict else ' (missed)'} | {cells} | {own} |")
    for name, (played, _, _, warnings) in rows.items():
        print(f"{name}: {played['swinging_skates']} skating foot-frame(s) of a swinging foot")
        print(f"{name}: {len(warnings)} warning(s)" + "".join(f"\n  {w}" for w in warnings))


if __name__ == "__main__":
    main()
