"""The one bake: read -> the walks -> course -> weights -> pose -> grounding -> feet -> write and verify -> report.

Each stage is a function of its own over all frames at once, taking and returning small records
(docs/architecture.md says which module holds which)."""

import gc
import time
from contextlib import contextmanager

import bpy

from ..blender import read, write
from ..choices import action_name
from ..core import course as courses
from ..core import names
from ..core.pose import ROLES
from ..core.report import Summary, build_report
from . import checks, cycles, motion, output
from .job import prepare
from .plan import plan_course
from .settings import Result, Settings


def bake(armature, terrain, path, walks, settings=None, scene=None, progress=None):
    """Bake `armature` walking along `path` over `terrain`; `walks` maps ROLES to Actions: the flat
    walk's, and the slope walks', any of which may be left out (absent or None).

    `progress(fraction, text)`, if given, hears of each stage as it starts.
    """
    with _collector_paused(), _writing(armature):
        return _bake(armature, terrain, path, walks, settings, scene, progress)


_BAKING = set()  # the session_uid of each armature a bake is writing and playing back


def baking(armature):
    """Whether a bake is writing `armature`'s Action (and playing it to check it): the live preview
    leaves such a rig alone."""
    return armature.session_uid in _BAKING


@contextmanager
def _writing(armature):
    _BAKING.add(armature.session_uid)
    try:
        yield
    finally:
        _BAKING.discard(armature.session_uid)


@contextmanager
def _collector_paused():
    """Python's cycle collector off over the bake: it makes few cycles, and the millions of small
    objects Blender's APIs take and give (the terrain's triangles as lists, each ray's answer) would set
    it off time and again, each time walking every live object (half the time of reading a large
    terrain). What the bake leaves is collected once it is on again."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _bake(armature, terrain, path, walks, settings, scene, progress):
    t0 = time.perf_counter()
    progress = progress or _silent
    settings = settings or Settings()
    progress(0.0, "Reading the rig, walks, terrain and path")
    name = action_name(settings.action_name, armature.name)
    job = prepare(armature, terrain, path, walks, settings, scene)
    write.check_action_name(name, settings.replace, set(job.walks.values()))
    progress(0.2, "Sampling the course")
    measured, course = survey(job)
    placed = place(job, measured, course, progress)
    progress(0.8, "Writing the Action")
    action, played, simplified = output.write_checked(job, name, course, placed, progress)
    placed.pose = None  # the report is built without it: a long bake's pose is its largest array
    summary = Summary(
        action.name,
        job.fps,
        {r: a.name for r, a in job.walks.items()},
        job.left_out,
        {r: v for r, v in zip(ROLES, measured.strides) if r in job.walks},
        time.perf_counter() - t0,
        job.ground.casts,
        job.preset,
        {r: names.point_spec(job.rig.names[b], end) for r, (b, end) in job.contacts.items()},
        job.warnings,
        simplified,
        settings.allow_ground_error,
        cycles.plane_notes(job, measured),
    )
    report = build_report(course, placed, played, summary)
    return Result(action, report, job.warnings, report["summary"]["notes"], report["summary"]["ground_notes"])


def survey(job):
    """The walks' and the course stages: (Cycles, Course)."""
    measured = cycles.measure(job)
    return measured, plan_course(job, measured)


def place(job, measured, course, progress=None):
    """The pose, grounding and feet stages: the Placed body and feet of every frame, refused (before
    anything is written) where the feet cannot reach the ground. The live preview plays what this gives,
    so it shows what a bake writes."""
    progress = progress or _silent
    progress(0.4, f"Blending {len(course.frames)} frames")
    pose = motion.blend(job, measured, course)
    progress(0.6, "Grounding the feet")
    grounded = motion.ground(job, measured, course, pose)
    placed = motion.paper(job, course, pose, grounded)
    if job.legs[0] is not None:
        placed = motion.feet(job, course, grounded, placed)
    checks.refuse_off_ground(job, course, placed)
    return placed


def _silent(fraction, text):
    pass


def analyze(terrain, path):
    """The course of `path` over `terrain` without baking: a survey dict and its lines of text."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    warnings = []
    route, ground = read.route(path, depsgraph, warnings), read.ground(terrain, depsgraph)
    survey = courses.survey(route, ground)

    def spans(pairs):
        return ", ".join(f"{a:.1f}-{b:.1f} m" for a, b in pairs)

    lines = [f"Path '{path.name}': {survey['length_m']:.2f} m"]
    if survey["theta_range_deg"]:
        (t0, t1), (p0, p1) = survey["theta_range_deg"], survey["phi_range_deg"]
        lines[0] += f"; θ {t0:.1f}° to {t1:.1f}°, φ {p0:.1f}° to {p1:.1f}°"
    if survey["steep_m"]:
        lines.append(f"Steeper than 45° at {spans(survey['steep_m'])} along the path (the weights clamp there)")
    if survey["off_terrain_m"]:
        lines.append(f"Off terrain '{terrain.name}' at {spans(survey['off_terrain_m'])} along the path")
    survey["lines"] = lines + warnings
    return survey
