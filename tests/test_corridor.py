"""Only the ground the walker can touch: the terrain's tree holds the triangles of a corridor around
the path (core.corridor.Corridor), and a bake over it is the bake over the whole terrain."""

import math

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps, keys
from mathutils import Matrix

from walker_addon.blender import read
from walker_addon.pipeline import Settings, bake

FLOAT32 = float(np.finfo(np.float32).eps)
VARYING = ("bake_seconds", "ray_casts_per_frame")  # what two equal bakes may differ by: time and rays cast


def _bakes(monkeypatch, build, settings):
    """((report, keys, Ground) of the bake over the corridor, and the same of the bake over the whole
    terrain), each in a scene of its own from `build()` (a bake leaves its Action on the rig, which a
    second bake in the same scene starts from); the corridor's last, its scene left loaded."""
    real, out = read.ground, []

    def spy(ob, depsgraph, route=None, half_width=None):
        out[-1].append(real(ob, depsgraph, route, half_width))
        return out[-1][-1]

    for whole in (True, False):
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        built, out = build(), [*out, []]
        ground = (lambda ob, depsgraph, route=None, half_width=None: spy(ob, depsgraph)) if whole else spy
        monkeypatch.setattr(read, "ground", ground)
        result = bake(built["armature"], built["terrain"], built["path"], built["walks"], Settings(**settings))
        out[-1][:0] = [result.report, keys(result.action), result.warnings]
    return out[::-1]


def _same(narrow, whole):
    """The two bakes' reports agree but for timing and rays; their keys are equal within float32 (the
    matrix products of the corridor's normals and the whole terrain's may round differently in float64,
    by 1e-16)."""
    (a, ka, _, _), (b, kb, _, _) = narrow, whole
    a, b = (dict(r, summary=dict(r["summary"])) for r in (a, b))
    for report in (a, b):
        for k in VARYING:
            report["summary"].pop(k)
    assert a == b
    assert ka.keys() == kb.keys()
    for k in ka:
        assert (np.abs(ka[k] - kb[k]) <= FLOAT32 * np.maximum(np.abs(kb[k]), 1.0)).all(), k


def _s_curve(name="Path", length=14.0):
    """A Bezier S-bend over the bumps: it curves left, then right."""
    pts = [(-length / 2, -3.0, 0), (-2.0, 2.5, 0), (2.0, -2.5, 0), (length / 2, 3.0, 0)]
    return B.curve(name, pts, kind="BEZIER")


def _walker():
    ob = B.rig("Hero")
    return ob, B.five_walks(ob)


@pytest.mark.parametrize("holes", ["error", "hold"])
def test_a_bumpy_terrain_and_a_curving_path_bake_as_over_the_whole_terrain(clean_bpy, monkeypatch, holes):
    """28,800 bumpy triangles, an S-bend path, the demo's rig and walks (full mode); with --holes hold a
    hole cut under the path, which the walker crosses on held ground. The corridor keeps a small share
    of the terrain, and the bake is the whole terrain's: report and keys. Played on every frame, the
    planted feet are on the ground."""

    def build():
        terrain = B.bumpy(n=120)
        if holes == "hold":
            _cut(terrain, lambda c: (np.abs(c[:, 0] - 1.0) < 0.6) & (np.abs(c[:, 1]) < 2.0))
        return B.demo_course() | dict(terrain=terrain, path=_s_curve())

    narrow, whole = _bakes(monkeypatch, build, dict(holes=holes))
    corridor, everything = narrow[3], whole[3]
    assert len(corridor.tris) < 0.5 * len(everything.tris)
    assert corridor.corridor is not None and everything.corridor is None  # it never had to widen
    _same(narrow, whole)
    report, warnings = narrow[0], narrow[2]
    if holes == "hold":
        assert any("holds the last ground" in w for w in warnings)
        return
    frames = [r["frame"] for r in report["frames"]]
    planted = np.array([r["planted"] for r in report["frames"]])
    ob, terrain = next(o for o in bpy.data.objects if o.type == "ARMATURE"), bpy.data.objects["Bumps"]
    gap = gaps(ob, terrain, report["summary"]["contact_points"], frames)
    feet = np.minimum(gap[:, 0], gap[:, 1]), np.minimum(gap[:, 2], gap[:, 3])
    for side, gap_side in enumerate(feet):
        assert np.abs(gap_side[planted[:, side]]).max() < 5e-3
    assert gap.min() > -5e-3


def test_the_demo_course_bakes_as_over_the_whole_terrain(clean_bpy, monkeypatch):
    """The demo's rig, walks, terrain and path: the corridor bake is the whole terrain's."""
    narrow, whole = _bakes(monkeypatch, B.demo_course, {})
    assert len(narrow[3].tris) < len(whole[3].tris)
    _same(narrow, whole)


def test_triangles_far_larger_than_the_corridor(clean_bpy):
    """A 200 m plane of two triangles: both are kept, and the walker bakes on the ground."""
    terrain = B.grid_mesh("Plane", (np.array([-100.0, 100.0]), np.zeros((2, 2))))
    ob, walks = _walker()
    path = B.line(length=6.0)
    result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    frames = [r["frame"] for r in result.report["frames"]]
    gap = gaps(ob, terrain, B.CONTACTS, frames)
    assert gap.min() > -5e-3 and np.abs(gap.min(axis=1)).max() < 5e-3
    depsgraph = bpy.context.evaluated_depsgraph_get()
    route = read.route(path, depsgraph, [])
    ground = read.ground(terrain, depsgraph, route, 1.0)
    ground.cast(route.points[:, :2])
    assert len(ground.tris) == 2


def test_a_point_outside_the_corridor_is_cast_on_the_whole_terrain(clean_bpy):
    """No bake Walker plans casts outside its corridor; if one did, the answer is the whole terrain's,
    not a miss."""
    terrain = B.bumpy()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    path = B.line(start=(-10, 0, 0), length=20.0)
    narrow = read.ground(terrain, depsgraph, read.route(path, depsgraph, []), 1.0)
    whole = read.ground(terrain, depsgraph)
    xy = np.array([[0.0, 0.3], [5.0, 20.0], [-25.0, -25.0]])  # on the path, then far off it
    assert narrow.corridor.covers(xy).tolist() == [True, False, False]
    got, want = narrow.cast(xy), whole.cast(xy)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
    assert narrow.corridor is None and len(narrow.tris) == len(whole.tris)


@pytest.mark.parametrize("shading", ["smooth", "flat", "sharp"])
def test_faces_split_and_shaded_as_blender_does(clean_bpy, shading):
    """Triangles, folded quads (either diagonal) and ngons split into Blender's own loop triangles, each
    corner with Blender's corner normal, whatever the domain the mesh is shaded in."""
    rng = np.random.default_rng(4)
    verts, faces = [], []
    for k in range(300):
        n = (3, 4, 4, 4, 6)[k % 5]
        a = np.sort(rng.uniform(0, 2 * math.pi, n))
        ring = np.column_stack([np.cos(a), np.sin(a), rng.uniform(0, 0.6, n)]) * rng.uniform(0.5, 1.5, (n, 1))
        ring[:, :2] += rng.uniform(-20, 20, 2)
        if n == 4 and k % 3:
            ring[0, :2] *= 0.2  # concave at its first corner: Blender splits it along the other diagonal
        faces.append(list(range(len(verts), len(verts) + n)))
        verts += ring.tolist()
    me = bpy.data.meshes.new("Faces")
    me.from_pydata(verts, [], faces)
    if shading != "flat":
        me.shade_smooth()
    if shading == "sharp":
        me.edges[5].use_edge_sharp = me.edges[40].use_edge_sharp = True
    ob = B.link(bpy.data.objects.new("Faces", me))
    ob.matrix_world = Matrix.Translation((1, 2, 3)) @ Matrix.Rotation(0.3, 4, "Z")
    ground = read.ground(ob, bpy.context.evaluated_depsgraph_get())
    me.calc_loop_triangles()
    loops = np.array([list(t.loops) for t in me.loop_triangles])
    corner_verts = np.array([lp.vertex_index for lp in me.loops])
    normals = np.array([list(me.corner_normals[i].vector) for i in loops.ravel()]).reshape(-1, 3, 3)
    world = normals @ np.array(ob.matrix_world.to_3x3()).T
    mine = sorted(zip(map(tuple, ground.tris), ground.corner_normals))
    blenders = sorted(zip(map(tuple, corner_verts[loops]), world))
    assert [t for t, _ in mine] == [t for t, _ in blenders]  # the same triangles, corners in Blender's order
    np.testing.assert_allclose([n for _, n in mine], [n for _, n in blenders], atol=1e-6)


def _cut(ob, where):
    """Delete the faces of `ob` whose centres (x, y) `where` selects."""
    import bmesh

    bm = bmesh.new()
    bm.from_mesh(ob.data)
    doomed = [f for f in bm.faces if where(np.array([f.calc_center_median()[:2]]))[0]]
    bmesh.ops.delete(bm, geom=doomed, context="FACES")
    bm.to_mesh(ob.data)
    bm.free()


def test_the_corridor_covers_every_point_within_its_width():
    """Points up to the half width from a winding route lie in marked cells; the corridor stays near
    it (nothing 2.5 half widths away is marked)."""
    from walker_addon.core.corridor import Corridor
    from walker_addon.core.path import Route

    t = np.linspace(0, 4 * math.pi, 200)
    route = Route(np.column_stack([t * 3, 5 * np.sin(t)]), smooth=True)
    corridor = Corridor(route, 1.5)
    rng = np.random.default_rng(2)
    on, heading = route.sample(rng.uniform(0, route.length, 20000))
    side = np.column_stack([-heading[:, 1], heading[:, 0]])
    near = on + side * rng.uniform(-1.5, 1.5, (len(on), 1))
    assert corridor.covers(near).all()
    far = on + side * 3.75 * rng.choice([-1, 1], (len(on), 1))
    assert not corridor.covers(far[_distance(route, far) > 3.7]).any()


def _distance(route, xy):
    """How far each point is from the route sampled every 2 cm."""
    pts, _ = route.sample(np.arange(0, route.length, 0.02))
    return np.array([np.linalg.norm(pts - p, axis=1).min() for p in xy])


def test_a_path_beside_the_terrain_is_refused_as_before(clean_bpy):
    """A path 100 m beside the terrain: its corridor holds no triangle, and the bake is refused as one
    over no ground, writing nothing."""
    from walker_addon.core.errors import WalkerError

    terrain = B.bumpy()
    ob, walks = _walker()
    before = set(bpy.data.actions)
    with pytest.raises(WalkerError) as refused:
        bake(ob, terrain, B.line(start=(100, 0, 0), length=6.0), walks, Settings(contacts=B.CONTACTS))
    assert str(refused.value).startswith("terrain 'Bumps' has no ground under path 'Path' at frames 1-")
    assert str(refused.value).endswith("or pass --holes hold to walk on over them")
    assert set(bpy.data.actions) == before


def _blenders_normals(ob):
    """{vertex indices of a triangle: (3, 3) world normals its corners shade with}, as Blender gives them,
    of `ob`'s mesh (no modifiers), turned by its world matrix (a rotation)."""
    me = ob.data
    me.calc_loop_triangles()
    loops = np.array([list(t.loops) for t in me.loop_triangles])
    corner_verts = np.array([lp.vertex_index for lp in me.loops])
    normals = np.array([list(me.corner_normals[i].vector) for i in loops.ravel()]).reshape(-1, 3, 3)
    return dict(zip(map(tuple, corner_verts[loops]), normals @ np.array(ob.matrix_world.to_3x3()).T))


def _loaded(ob, depsgraph, path):
    """The Ground of `ob` on a corridor a metre wide around `path`, its triangles loaded by casts every
    5 cm over the corridor's cells."""
    ground = read.ground(ob, depsgraph, read.route(path, depsgraph, []), 1.0)
    corridor = ground.corridor
    x, y = np.meshgrid(*(np.arange(n) * corridor.cell + o for n, o in zip(corridor.marked.shape, corridor.origin)))
    corners = np.column_stack([x.ravel(), y.ravel()])
    xy = (corners[:, None] + np.mgrid[0:1:0.25, 0:1:0.25].reshape(2, -1).T * corridor.cell).reshape(-1, 2)
    ground.cast(xy[corridor.covers(xy)])
    assert ground.corridor is corridor  # it never had to widen
    return ground


@pytest.mark.parametrize("split", [3, 1, 0])
@pytest.mark.parametrize("shading", ["smooth", "flat"])
def test_triangles_and_quads_shade_as_blender_does(clean_bpy, shading, split):
    """A connected, uneven, jittered grid of quads with every third one split in two (so vertices
    join quads and triangles at many angles), or all or none of them (faces of one size, a face's
    corners a row), an edge of no length and a triangle of no area, shaded smooth or flat: the normals
    Walker works out for its triangles and quads are Blender's own, on the whole terrain and on a
    corridor of it."""
    rng = np.random.default_rng(7)
    n = 24
    xs = np.arange(n + 1, dtype=float)
    x, y = np.meshgrid(xs, xs)
    verts = np.column_stack([(x + rng.uniform(-0.3, 0.3, x.shape)).ravel(), y.ravel(), rng.uniform(0, 0.8, x.size)])
    verts[:, :2] += 20.0  # far enough from the origin for float32 to round
    verts[31] = verts[30]  # an edge of no length
    verts[1] = verts[n + 2] = verts[0]  # the first split quad's first triangle (0, 1, n + 2): no area
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    faces = []
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    for k, (a, b, c, d) in enumerate(quads):
        faces += [(a, b, c), (a, c, d)] if split and k % split == 0 else [(a, b, c, d)]
    me = bpy.data.meshes.new("Grid")
    me.from_pydata(verts.tolist(), [], [list(map(int, f)) for f in faces])
    if shading == "smooth":
        me.shade_smooth()
    ob = B.link(bpy.data.objects.new("Grid", me))
    ob.matrix_world = Matrix.Translation((1, 2, 3)) @ Matrix.Rotation(0.3, 4, "Z")
    assert me.normals_domain == ("POINT" if shading == "smooth" else "FACE")
    assert read._mesh_fingerprint(me).size == {3: 0, 1: 3, 0: 4}[split]
    depsgraph = bpy.context.evaluated_depsgraph_get()
    path = B.line(start=(18.0, 28.0, 0.0), length=12.0)
    blenders = _blenders_normals(ob)
    for ground in (read.ground(ob, depsgraph), _loaded(ob, depsgraph, path)):
        mine = dict(zip(map(tuple, ground.ids[ground.tris]), ground.corner_normals))
        assert set(mine) <= set(blenders)
        np.testing.assert_allclose([mine[t] for t in mine], [blenders[t] for t in mine], atol=1e-6)
    assert len(mine) < len(blenders)  # the corridor's triangles, their normals from their faces alone


def test_faces_of_one_size_past_four_load_as_blender_splits_and_shades_them(clean_bpy):
    """A grid of pentagons (each quad with a corner more, at the middle of its lower edge): faces all of
    one size, ngons shaded by corner. The corridor's triangles and their normals are Blender's own."""
    n, rng = 20, np.random.default_rng(9)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    x, y = np.meshgrid(np.arange(n + 1, dtype=float), np.arange(n + 1, dtype=float))
    grid = np.column_stack([x.ravel(), y.ravel(), rng.uniform(0, 0.5, x.size)])
    mid = (grid[idx[:-1, :-1]] + grid[idx[:-1, 1:]]).reshape(-1, 3) / 2  # the middle of each lower edge
    m = len(grid) + np.arange(n * n).reshape(n, n)
    faces = np.stack([idx[:-1, :-1], m, idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 5)
    me = bpy.data.meshes.new("Pentagons")
    me.from_pydata(np.concatenate([grid, mid]).tolist(), [], faces.tolist())
    me.shade_smooth()
    ob = B.link(bpy.data.objects.new("Pentagons", me))
    ob.matrix_world = Matrix.Rotation(0.3, 4, "Z")
    faces_read = read._mesh_fingerprint(me)
    assert faces_read.size == 5 and faces_read.domain == "CORNER"
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ground = _loaded(ob, depsgraph, B.line(start=(-2.0, 8.0, 0.0), length=10.0))
    mine, blenders = dict(zip(map(tuple, ground.ids[ground.tris]), ground.corner_normals)), _blenders_normals(ob)
    assert 0 < len(mine) < len(blenders) and set(mine) <= set(blenders)
    np.testing.assert_allclose([mine[t] for t in mine], [blenders[t] for t in mine], atol=1e-6)


def test_triangles_and_pentagons_in_turn_are_not_taken_for_quads(clean_bpy):
    """Triangles and pentagons in turn: four corners a face and two loop triangles a face on average, as
    quads have, but not quads. The faces' starts and sizes read are Blender's; quads past the first block
    of triangles' faces checked are told quads."""
    verts, faces = [], []
    for k in range(40):
        n = 3 if k % 2 else 5
        a = np.linspace(0, 2 * math.pi, n, endpoint=False)
        faces.append(list(range(len(verts), len(verts) + n)))
        verts += np.column_stack([np.cos(a) + 3 * k, np.sin(a), np.zeros(n)]).tolist()
    me = bpy.data.meshes.new("InTurn")
    me.from_pydata(verts, [], faces)
    assert len(me.loops) == 4 * len(me.polygons) and len(me.loop_triangles) == 2 * len(me.polygons)
    got = read._mesh_fingerprint(me)
    assert got.size == 0 and got.starts.tolist() == [p.loop_start for p in me.polygons]
    assert got.sizes(np.arange(len(me.polygons))).tolist() == [p.loop_total for p in me.polygons]
    side = math.isqrt(read.PAIRS) + 2  # vertices a side: quads past the first block of pairs checked
    grid = B.grid_mesh("Quads", (np.arange(side, dtype=float), np.zeros((side, side)))).data
    face = np.empty(len(grid.loop_triangle_polygons), dtype=np.int32)
    grid.loop_triangle_polygons.foreach_get("value", face)
    assert len(grid.polygons) > read.PAIRS and read._two_a_face(face)  # told from the triangles' faces alone
    assert read._mesh_fingerprint(grid).size == 4


def test_where_triangles_meet_the_corridor_answers_as_the_whole_terrain(clean_bpy):
    """Points on the bumpy grid's vertices and edges, where a ray may find any of the triangles that meet
    there and two trees find different ones: the corridor's tree and the whole terrain's give the very
    same ground points and normals, the hit triangle's plane in float64 either way."""
    terrain = B.bumpy(n=120)  # vertices every 0.5 m
    depsgraph = bpy.context.evaluated_depsgraph_get()
    path = B.line(start=(-8.0, 0.0, 0.0), length=16.0)
    narrow = read.ground(terrain, depsgraph, read.route(path, depsgraph, []), 1.0)
    whole = read.ground(terrain, depsgraph)
    x, y = np.meshgrid(np.arange(-7.0, 7.0, 0.25), np.arange(-0.75, 1.0, 0.25))  # vertices, edge middles
    xy = np.column_stack([x.ravel(), y.ravel()])
    assert narrow.corridor.covers(xy).all()
    (points, normals, hit), (points_whole, normals_whole, hit_whole) = narrow.cast(xy), whole.cast(xy)
    assert hit.all() and hit_whole.all()
    np.testing.assert_array_equal(points, points_whole)
    np.testing.assert_allclose(normals, normals_whole, rtol=0, atol=1e-15)
    assert narrow.corridor is not None  # it never had to widen


@pytest.mark.parametrize("domain", ["POINT", "FACE"])
def test_custom_normals_on_points_or_faces_are_blenders_own(clean_bpy, domain):
    """Custom normals stored on the points or the faces (as Geometry Nodes' Set Mesh Normal leaves them),
    where the mesh's normals_domain says POINT or FACE as for a mesh shaded smooth or flat: the terrain
    shades with those normals, not ones worked out from its positions, on the whole terrain and on a
    corridor of it."""
    terrain = B.bumpy(n=40)
    me = terrain.data
    normals = me.attributes.new("custom_normal", "FLOAT_VECTOR", domain)
    tilt = np.random.default_rng(3).uniform(-0.5, 0.5, (len(normals.data), 3)) + [0.0, 0.0, 1.0]
    normals.data.foreach_set("vector", (tilt / np.linalg.norm(tilt, axis=1, keepdims=True)).astype(np.float32).ravel())
    assert me.normals_domain == domain
    terrain.matrix_world = Matrix.Rotation(0.3, 4, "Z")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    blenders = _blenders_normals(terrain)
    path = B.line(start=(-8.0, 0.0, 0.0), length=16.0)
    for ground in (read.ground(terrain, depsgraph), _loaded(terrain, depsgraph, path)):
        mine = dict(zip(map(tuple, ground.ids[ground.tris]), ground.corner_normals))
        assert len(mine) > 50
        np.testing.assert_allclose([mine[t] for t in mine], [blenders[t] for t in mine], atol=1e-6)


def test_triangles_load_as_casts_reach_them_and_answer_as_the_whole_terrain(clean_bpy):
    """Three casts along a curving path over a bumpy grid of 10 cm quads, as two feet 20 cm apart would
    be, each partly where the one before cast: each loads a tree of the triangles under its new cells
    alone, and answers as the whole terrain's tree; all of them load a small share of the corridor's
    triangles. A fresh copy of the ground (another bake of the same course) loads nothing more and
    answers the same."""
    terrain = B.bumpy(size=20.0, n=200)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    route = read.route(_s_curve(), depsgraph, [])
    whole, narrow = read.ground(terrain, depsgraph), read.ground(terrain, depsgraph, route, 1.0)
    on, heading = route.sample(np.linspace(0.0, route.length, 900))
    side = np.column_stack([-heading[:, 1], heading[:, 0]]) * 0.1 * (-1.0) ** np.arange(900)[:, None]
    casts = [(on + side)[:400], (on + side)[300:700], (on - side)[600:]]
    for k, xy in enumerate(casts):
        (points, normals, hit), (points_whole, normals_whole, hit_whole) = narrow.cast(xy), whole.cast(xy)
        assert hit.all() and hit_whole.all()
        np.testing.assert_array_equal(points, points_whole)
        np.testing.assert_allclose(normals, normals_whole, rtol=0, atol=1e-15)
        assert len(narrow.trees.trees) == k + 1
    assert narrow.corridor is not None  # it never had to widen
    corners = np.array([[terrain.data.vertices[v].co[:2] for v in f.vertices] for f in terrain.data.polygons])
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    samples, _ = route.sample(np.arange(0.0, route.length, 0.05))
    gap = np.maximum(np.maximum(lo[:, None] - samples, samples - hi[:, None]), 0.0)  # each face to each sample
    within = (np.linalg.norm(gap, axis=2).min(axis=1) <= 1.0).sum()  # quads within the corridor's width
    assert len(narrow.tris) < 0.35 * 2 * within  # two triangles a quad
    again = read.ground(terrain, depsgraph, route, 1.0)
    assert again.trees is narrow.trees
    np.testing.assert_array_equal(again.cast(casts[1])[0], whole.cast(casts[1])[0])
    assert len(again.trees.trees) == 3


@pytest.mark.parametrize("made", ["turned and stretched", "mirrored, subdivided and displaced"])
def test_a_transformed_or_modified_terrain_bakes_as_over_the_whole_terrain(clean_bpy, monkeypatch, made):
    """A terrain moved, turned and scaled unevenly; or mirrored (negative scale) under a Subdivision
    and a Displace by a Clouds texture, as users shape ground: the corridor's bake is the whole
    terrain's, report and keys, from a small share of its triangles."""

    def build():
        if made == "turned and stretched":
            terrain = B.bumpy(n=120)
            turn = Matrix.Rotation(0.5, 4, "Z") @ Matrix.Diagonal((1.3, 0.8, 1.5, 1.0))
            terrain.matrix_world = Matrix.Translation((0.7, -0.4, 0.3)) @ turn
        else:
            terrain = B.bumpy(n=40)
            terrain.matrix_world = Matrix.Diagonal((-1.0, 1.0, 1.0, 1.0))
            terrain.modifiers.new("Subdivision", "SUBSURF").levels = 2
            shape = terrain.modifiers.new("Displace", "DISPLACE")
            shape.texture, shape.strength, shape.direction = bpy.data.textures.new("Clouds", "CLOUDS"), 0.15, "Z"
        return B.demo_course() | dict(terrain=terrain, path=_s_curve())

    narrow, whole = _bakes(monkeypatch, build, {})
    assert len(narrow[3].tris) < 0.1 * len(whole[3].tris)
    _same(narrow, whole)


def _winding_corridor():
    from walker_addon.core.corridor import Corridor
    from walker_addon.core.path import Route

    t = np.linspace(0, 4 * math.pi, 200)
    return Corridor(Route(np.column_stack([t * 3, 5 * np.sin(t)]), smooth=True), 1.5)


@pytest.mark.parametrize("size", [3, 4, 5, None])
def test_face_cell_ranges_are_their_corners_least_and_greatest_cells(size):
    """Corridor.ranges (a corner and a block of faces at a time for faces of one size, reduceat for mixed
    ones) against each face's own corners, cell by cell: faces across the grid's edges and far off it,
    widened by eps or not, more faces than a block holds."""
    from walker_addon.core import corridor as C

    corridor, rng = _winding_corridor(), np.random.default_rng(5)
    lo, hi = corridor.origin - 5.0, corridor.origin + np.array(corridor.marked.shape) * corridor.cell + 5.0
    xy = rng.uniform(lo, hi, (3000, 2)).T.astype(np.float32)
    sizes = rng.integers(3, 6, C.FACES + 999) if size is None else np.full(C.FACES + 999, size)
    corners = rng.integers(0, xy.shape[1], int(sizes.sum())).astype(np.int32)
    starts = (np.cumsum(sizes) - sizes).astype(np.int32)
    for eps in (0.0, 0.3 * corridor.cell):
        got_lo, got_hi = corridor.ranges(xy, corners, starts, size or 0, eps)
        low, high = (corridor._cells_of(xy, s).view(np.int16).reshape(-1, 2) for s in (-eps, eps))  # a vertex's
        assert low.min() == -1 and high.max() == max(corridor.marked.shape)  # some off the grid's edges
        want_lo, want_hi = zip(
            *((low[own].min(axis=0), high[own].max(axis=0)) for own in np.split(corners, starts[1:]))
        )
        assert np.array_equal(got_lo, np.transpose(want_lo)) and np.array_equal(got_hi, np.transpose(want_hi))


@pytest.mark.parametrize("cells", [7, 12])
def test_faces_overlap_the_cells_their_ranges_hold(cells):
    """Corridor.overlapping's test (the faces whose first cell lies within the largest range before a
    True cell, found from a few True cells' windows or, for many, a summed-area count, unless a range
    is over WINDOW cells; of those, four corner cells, the middles of ranges of three cells, a
    summed-area count for wider ones) against every cell of each face's range, ranges from one cell to
    seven or twelve, off the grid's edges too."""
    from walker_addon.core.corridor import WINDOW

    corridor, rng = _winding_corridor(), np.random.default_rng(6)
    shape = np.array(corridor.marked.shape)
    lo = np.stack([rng.integers(-1, n + 1, 40000) for n in shape]).astype(np.int32)
    hi = np.minimum(lo + rng.integers(0, cells, lo.shape), shape[:, None]).astype(np.int32)
    assert ((hi - lo).max() >= WINDOW) == (cells > WINDOW)
    test = corridor.overlapping(lo, hi)
    for share in (0.001, 0.02, 0.3):
        cells = rng.random(corridor.marked.shape) < share
        padded = np.pad(cells, 1)  # the rows past the edges hold nothing
        want = [padded[a + 1 : c + 2, b + 1 : d + 2].any() for a, b, c, d in zip(*lo, *hi)]
        assert np.array_equal(test(cells), want)


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("size", [3, 4, None])
def test_faces_near_the_corridor_are_those_a_marked_cell_lies_by(size, axis):
    """Corridor.near (one lookup a face, in a grid dilated by the largest face's range and a cell, a
    block of faces at a time) against every cell of each face's window: from that margin before its
    first cell to the margin and the largest range past it. Faces off the grid's edges too, more than
    a block holds, the largest of them in the last block and along one axis."""
    from walker_addon.core import corridor as C

    corridor, rng = _winding_corridor(), np.random.default_rng(8)
    sizes = rng.integers(3, 6, C.FACES + 999) if size is None else np.full(C.FACES + 999, size)
    grid_lo = corridor.origin - 3 * corridor.cell
    grid_hi = corridor.origin + (np.array(corridor.marked.shape) + 3) * corridor.cell
    centres = np.repeat(rng.uniform(grid_lo, grid_hi, (len(sizes), 2)), sizes, axis=0)
    xy = centres + rng.uniform(-1.2, 1.2, centres.shape) * corridor.cell
    stretch = np.zeros((2, 2))
    stretch[:, axis] = 3.2, -3.2
    xy[-2:] = centres[-2:] + stretch * corridor.cell  # the last face the largest, along `axis`
    xy = xy.T.astype(np.float32)
    corners = np.arange(xy.shape[1], dtype=np.int32)  # each face its own vertices
    starts = (np.cumsum(sizes) - sizes).astype(np.int32)
    got = corridor.near(xy, corners, starts, size or 0)
    lo, hi = corridor.ranges(xy, corners, starts, size or 0)
    span = int((hi - lo).max())
    margin = span + 1
    assert span == int((hi - lo)[axis, -1]) >= 6  # the last face's range is the largest
    padded = np.pad(corridor.marked, 1)  # the rows past the edges hold nothing
    window = [(np.maximum(a + 1 - margin, 0), a + 2 + margin + span) for a in (lo[0], lo[1])]
    want = [padded[a0:a1, b0:b1].any() for a0, a1, b0, b1 in zip(*window[0], *window[1])]
    assert np.array_equal(got, want) and 0.05 < got.mean() < 0.95


def test_a_face_larger_than_a_long_corridor_is_near_it_in_little_memory():
    """One quad under a 2 km path: near's dilation by the largest face's range, some 11,000 cells, reaches
    no farther than the grid's sides (its summed-area table took 5 GB)."""
    import tracemalloc

    from walker_addon.core.corridor import Corridor
    from walker_addon.core.path import Route

    corridor = Corridor(Route(np.array([[0.0, 0.0], [2000.0, 0.0]]), smooth=False), 1.5)
    xy = np.array([[-10, 2010, 2010, -10], [-10, -10, 10, 10]], dtype=np.float32)
    tracemalloc.start()
    try:
        near = corridor.near(xy, np.arange(4, dtype=np.int32), np.zeros(1, dtype=np.int32), 4)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert max(corridor.marked.shape) > 10000 and near.tolist() == [True] and peak < 50e6
