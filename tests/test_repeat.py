"""Repeatability (docs/errors.md): the same inputs give the same keys; baking twice gives two Actions
or replaces the first. Undo after a bake: tests/test_addon.py::test_bake_is_one_undo_step."""

import os
import subprocess
import sys

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import keys

import walker_addon
from walker_addon.core.errors import WalkerError
from walker_addon.pipeline import Settings, bake
from walker_addon.pipeline.history import bake_recorded

CLI = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", "bake_cli.py")


@pytest.fixture
def course(clean_bpy):
    ob = B.rig("Hero")
    walks = B.five_walks(ob)
    return ob, B.bumpy(), B.curve("Route", [(-8, -4, 0), (-2, 3, 0), (3, -3, 0), (8, 4, 0)], "BEZIER"), walks


def test_same_inputs_same_keys(course):
    """Bit for bit, as long as the inputs are the same: here the armature is put back as it was
    before the second bake (the first one animates its transform and pose)."""
    ob, terrain, path, walks = course
    basis = ob.matrix_basis.copy()
    a = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="first"))
    ob.animation_data.action = None
    ob.matrix_basis = basis
    for pb in ob.pose.bones:
        pb.matrix_basis.identity()
    b = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="second"))
    ka, kb = keys(a.action), keys(b.action)
    assert ka.keys() == kb.keys() and len(ka) > 10
    for key in ka:
        assert np.array_equal(ka[key], kb[key]), key
    assert a.report["frames"] == b.report["frames"]
    # Baked again with the first bake playing, the armature's current transform differs by float32
    # rounding, and so do the keys, by as little.
    c = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="third"))
    for key, value in keys(c.action).items():
        np.testing.assert_allclose(value, ka[key], atol=1e-5, err_msg=str(key))


def test_same_file_same_keys_from_the_command_line(course, tmp_path):
    """Two CLI bakes of one saved file, each in its own process, write identical keys."""
    blend = str(tmp_path / "in.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    contacts = ",".join(f"{k}={v}" for k, v in B.CONTACTS.items())
    for out in ("a.blend", "b.blend"):
        p = subprocess.run(
            [
                sys.executable,
                CLI,
                "--blend",
                blend,
                "--out",
                str(tmp_path / out),
                "--contacts",
                contacts,
                "--terrain",
                "Bumps",
                "--path",
                "Route",
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert p.returncode == 0, p.stderr
    baked = []
    for out in ("a.blend", "b.blend"):
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / out))
        baked.append(keys(bpy.data.actions["Hero_walk"]))
    assert baked[0].keys() == baked[1].keys()
    for key in baked[0]:
        assert np.array_equal(baked[0][key], baked[1][key]), key


def test_bake_twice(course):
    ob, terrain, path, walks = course
    first = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS)).action
    second = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="Hero_walk_2")).action
    assert first != second and {first.name, second.name} == {"Hero_walk", "Hero_walk_2"}
    assert keys(first).keys() == keys(second).keys()
    with pytest.raises(WalkerError, match="an Action named 'Hero_walk' already exists; pass --replace"):
        bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    replaced = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, replace=True)).action
    assert replaced.name == "Hero_walk" and [a.name for a in bpy.data.actions].count("Hero_walk") == 1
    assert "Hero_walk_2" in bpy.data.actions and ob.animation_data.action == replaced


def test_rebake_of_the_rigs_own_bake_replaces_it(course):
    """bake_recorded (the panel's and the CLI's bake) replaces the rig's own last bake without
    --replace; an Action of that name that is not its own last bake still needs it."""
    ob, terrain, path, walks = course
    registered = hasattr(bpy.types.Object, "walker")
    if not registered:
        walker_addon.register()
    try:
        bake_recorded(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
        again = bake_recorded(ob, terrain, path, walks, Settings(contacts=B.CONTACTS)).action
        assert again.name == "Hero_walk" and [a.name for a in bpy.data.actions].count("Hero_walk") == 1
        ob.walker.baked_action = None  # forgotten: the Action is now just another Action of that name
        with pytest.raises(WalkerError, match="already exists; pass --replace"):
            bake_recorded(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    finally:
        if not registered:
            walker_addon.unregister()


def test_replacing_an_action_whose_name_is_as_long_as_blender_allows(clean_bpy):
    """The Action being replaced steps aside under a name of its own even when the output's name is
    at Blender's length limit, and a name past that limit is refused with the file as it was."""
    from walker_addon.blender import write

    ob = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(ob)
    longest = bpy.types.ID.bl_rna.properties["name"].length_max - 1
    frames, channels = np.arange(1, 6), [("location", 0, "Object Transforms", np.arange(5.0))]
    name = "A" * longest
    write.write_bake(ob, name, frames, channels, set())
    second = write.write_bake(ob, name, frames, channels, set())
    assert second.name == name and ob.animation_data.action == second
    assert [a.name for a in bpy.data.actions] == [name]
    with pytest.raises(WalkerError, match="shorter --action-name"):
        write.write_bake(ob, "B" * (longest + 1), frames, channels, set())
    assert [a.name for a in bpy.data.actions] == [name] and ob.animation_data.action == second
