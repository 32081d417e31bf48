"""Library data: a rig, its walks, terrain and path linked from another .blend, baked as Blender allows.

A linked armature cannot be changed (Blender saves none of it), so it is refused; a library override of
it, or a local object whose armature data (its bones) is linked, gets a local Action, assigned and
kept in the saved file with the armature's Walker record. The library's rig already plays a bake of
its own, 'Hero_walk', which stays the library's: the shot's bake takes its name beside it.
"""

import json
import os
import subprocess
import sys

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps

import walker_addon
from walker_addon.core.errors import WalkerError
from walker_addon.core.pose import ROLES
from walker_addon.pipeline.history import bake_recorded, bake_settings

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
WALKS = {role: f"walk_{role}" for role in ROLES}
CONTACTS = ",".join(f"{k}={v}" for k, v in B.CONTACTS.items())


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """lib.blend: the rig 'Hero' in collection 'Char', its Walker settings filled, playing the library's
    own bake 'Hero_walk' over the bumpy 'Ground' along 'Path'. Walker is registered for the module."""
    walker_addon.register()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    char = bpy.data.collections.new("Char")
    bpy.context.scene.collection.children.link(char)
    hero = B.rig("Hero")
    bpy.context.scene.collection.objects.unlink(hero)
    char.objects.link(hero)
    st = hero.walker
    for role, action in B.five_walks(hero).items():
        setattr(st, role, action)
    st.terrain, st.path = B.bumpy("Ground", size=20.0, n=40), B.curve("Path", [(-4, -2, 0), (0, 2, 0), (4, -1, 0)])
    for role, spec in B.CONTACTS.items():
        point = getattr(st, role)
        point.bone, point.end = spec.split(":")
    bake_recorded(hero, st.terrain, st.path, st.walks(), bake_settings(st))
    path = str(tmp_path_factory.mktemp("library") / "lib.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    yield path
    walker_addon.unregister()


def link(library, objects=(), collections=(), armatures=(), actions=()):
    """A fresh file with the named data linked from `library`; the objects and collections in its scene."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    with bpy.data.libraries.load(library, link=True) as (_, linked):
        linked.objects, linked.collections = list(objects), list(collections)
        linked.armatures, linked.actions = list(armatures), list(actions)
    for ob in linked.objects:
        bpy.context.scene.collection.objects.link(ob)
    for coll in linked.collections:
        bpy.context.scene.collection.children.link(coll)
    return linked


def linked_shot(library):
    link(library, objects=("Ground", "Path"), collections=("Char",))


def override_shot(library):
    """The linked rig's object overridden in place (Object > Library Override > Make on the object)."""
    linked = link(library, objects=("Hero", "Ground", "Path"))
    linked.objects[0].override_create(remap_local_usages=True)


def hierarchy_shot(library):
    """The character's collection overridden with its hierarchy in place of the linked one, as Make
    Library Override does (Blender 5.3 overrides only a collection that is in the scene)."""
    char = link(library, objects=("Ground", "Path"), collections=("Char",)).collections[0]
    char.override_hierarchy_create(bpy.context.scene, bpy.context.view_layer)
    bpy.context.scene.collection.children.unlink(char)


def local_object_shot(library):
    """A local object whose armature data (the bones) is linked, its Walker settings pointing at the
    linked walks; the library's bake of the rig is linked too, so its name is taken there."""
    linked = link(library, objects=("Ground", "Path"), armatures=("Hero",), actions=(*WALKS.values(), "Hero_walk"))
    hero = B.link(bpy.data.objects.new("Hero", linked.armatures[0]))
    for role, name in WALKS.items():
        setattr(hero.walker, role, bpy.data.actions[name])
    hero.walker.previous_action = bpy.data.actions["Hero_walk"]  # a user, so the saved file keeps it linked


def save(build, library, folder):
    build(library)
    path = str(folder / f"{build.__name__}.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def run(*args):
    return subprocess.run([sys.executable, CLI, *args], capture_output=True, text=True, cwd=ROOT, timeout=300)


@pytest.mark.parametrize("build", [override_shot, hierarchy_shot, local_object_shot], ids=lambda b: b.__name__)
def test_an_override_or_a_local_object_of_linked_data_is_baked_and_kept(library, tmp_path, build):
    """Baked from the command line with linked walks, terrain and path, the rig picked as the file's only
    armature (the linked one behind an override does not count), the output reopened: the rig
    plays a local Action 'Hero_walk' (the library's is still there, untouched), which has a user and
    is in the Walker record, and Blender's own evaluation of every frame puts the lowest heel or toe
    point within 1 mm of the linked terrain."""
    shot = save(build, library, tmp_path)
    out, report = str(tmp_path / "out.blend"), str(tmp_path / "report.json")
    p = run(
        "--blend",
        shot,
        "--out",
        out,
        "--report",
        report,
        "--terrain",
        "Ground",
        "--path",
        "Path",
        "--contacts",
        CONTACTS,
    )
    assert p.returncode == 0, p.stderr
    assert "walker: armature: 'Hero' (the only armature in the file)" in p.stdout  # an override hides its linked rig
    bpy.ops.wm.open_mainfile(filepath=out, load_ui=False)
    hero = bpy.data.objects[("Hero", None)]
    assert (hero.override_library is not None) == (build is not local_object_shot)
    action = hero.animation_data.action
    assert action.name == "Hero_walk" and action.library is None and action.users >= 1
    assert hero.animation_data.action_slot is not None
    assert hero.walker.baked_action == action and json.loads(hero.walker.last_summary)["action"] == "Hero_walk"
    theirs = bpy.data.actions.get(("Hero_walk", bpy.data.libraries[0].filepath))
    assert theirs is not None and theirs != action, "the library's own bake is still linked"
    first, last = json.load(open(report))["summary"]["frame_range"]
    frames = np.arange(first, last + 1)
    assert len(frames) > 50
    terrain = bpy.data.objects["Ground"]
    assert terrain.library is not None
    lowest = gaps(hero, terrain, B.CONTACTS, frames).min(axis=1)
    assert np.abs(lowest).max() < 1e-3, f"frame {frames[np.abs(lowest).argmax()]}: {lowest[np.abs(lowest).argmax()]} m"


def linked_refusal(message):
    assert "armature 'Hero' is linked from library '" in message and "lib.blend'" in message, message
    assert "make a library override (Object > Library Override > Make) or make it local" in message, message


def test_a_linked_armature_is_refused_by_the_command_line_before_anything_is_written(library, tmp_path):
    shot = save(linked_shot, library, tmp_path)
    out = str(tmp_path / "out.blend")
    p = run("--blend", shot, "--out", out, "--armature", "Hero", "--contacts", CONTACTS)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("walker: error: "), p.stderr
    linked_refusal(lines[0])
    assert not os.path.exists(out)


def test_a_linked_armature_is_refused_by_bake_and_the_panel_changing_nothing(library, tmp_path):
    bpy.ops.wm.open_mainfile(filepath=save(linked_shot, library, tmp_path), load_ui=False)
    hero = bpy.data.objects["Hero"]
    assert hero.library is not None
    before = {a.name_full for a in bpy.data.actions}
    st = hero.walker
    with pytest.raises(WalkerError) as exc:
        bake_recorded(hero, st.terrain, st.path, st.walks(), bake_settings(st))
    linked_refusal(str(exc.value))
    bpy.context.view_layer.objects.active = hero
    with pytest.raises(RuntimeError) as exc:  # pip bpy raises an operator's ERROR report
        bpy.ops.walker.bake()
    assert str(exc.value).startswith("Error: "), exc.value
    linked_refusal(str(exc.value))
    assert {a.name_full for a in bpy.data.actions} == before
    assert hero.animation_data.action.name_full == "Hero_walk [lib.blend]"
