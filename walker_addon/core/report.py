"""The bake report: one row per frame and a summary, as plain JSON-ready data."""

from dataclasses import dataclass, field

import numpy as np

from .grounding import CONTACT_ROLES
from .slopes import left_out_notes


def _range(a):
    return [round(float(np.min(a)), 3), round(float(np.max(a)), 3)]


def _spans(frames):
    """[[first, last]] of each run of consecutive frames in the sorted frames given."""
    frames = np.asarray(frames, dtype=int)
    return [[int(run[0]), int(run[-1])] for run in np.split(frames, np.flatnonzero(np.diff(frames) != 1) + 1)]


def rounded(a, digits):
    """`a` as (nested) lists of Python floats, each exactly `round(float(v), digits)`.

    numpy rounds by scaling, which can land the other side of a half where the scaled value is not
    exact; those few values (within a hair of a half) are rounded by Python itself.
    """
    a = np.asarray(a, dtype=float)
    out = np.round(a, digits)
    scaled = a * 10.0**digits
    with np.errstate(invalid="ignore"):
        near = np.abs(np.abs(scaled - np.floor(scaled)) - 0.5) <= 1e-9 * np.maximum(1.0, np.abs(scaled))
    for i in zip(*np.nonzero(near)):
        out[i] = round(float(a[i]), digits)
    return out.tolist()


@dataclass
class Summary:
    """What the report says of a bake beyond its course, placement and playback check."""

    action: str
    fps: float
    walks: dict  # role -> the name of its Action, for each walk given
    left_out: tuple  # the walks left out (roles), ROLES order
    strides: dict  # role -> metres per cycle (None where not derived), for each walk given
    seconds: float
    casts: int  # ray casts made
    contacts: str  # the preset (or "given", or the legs names.HIERARCHY) the heel and toe points came from
    points: dict  # role -> the point as --contacts names it ("BONE:head", or "BONE:X/Y/Z" as derived)
    warnings: list
    simplify: dict | None = None
    allowed_ground_error_mm: float | None = None  # what --allow-ground-error accepted, when given
    ground_notes: list = field(default_factory=list)  # walks made on other ground than their slot's


def build_report(course, placed, played, summary):
    """The report of a bake: a row per frame of its Course and Placed records, and a summary with
    the checks.Playback figures and the Summary."""
    return {"summary": _summary(course, placed, played, summary), "frames": _rows(course, placed)}


def _rows(course, placed):
    w, ground = course.weights, course.ground
    heading_deg = np.degrees(np.arctan2(course.heading[:, 1], course.heading[:, 0]))
    columns = zip(
        np.asarray(course.frames).tolist(),
        rounded(np.degrees(course.theta), 4),
        rounded(np.degrees(course.phi), 4),
        rounded(w.fb, 5),
        rounded(w.lr, 5),
        rounded(course.pos, 5),
        rounded(heading_deg, 3),
        rounded(ground, 5),
        rounded(placed.offset - ground[:, 2], 5),
        np.asarray(placed.support).tolist(),
        np.asarray(placed.planted[:, :2], dtype=bool).tolist(),
    )
    return [
        {
            "frame": int(f),
            "theta": t,
            "phi": p,
            "w_fb": wf,
            "w_lr": wl,
            "position": xyz,
            "heading": h,
            "ground": g,
            "body_offset": b,
            "support": CONTACT_ROLES[int(k)],
            "planted": pl,
        }
        for f, t, p, wf, wl, xyz, h, g, b, k, pl in columns
    ]


def _summary(course, placed, played, summary):
    frames, w = course.frames, course.weights
    distance = float(course.s[-1] - course.s[0])
    duration = (len(frames) - 1) / summary.fps
    out = {
        "action": summary.action,
        "frames": len(frames),
        "frame_range": [int(frames[0]), int(frames[-1])],
        "theta_range_deg": _range(np.degrees(course.theta)),
        "phi_range_deg": _range(np.degrees(course.phi)),
        "w_fb_range": _range(w.fb),
        "w_lr_range": _range(w.lr),
        "worst_ground_error_mm": round(float(played.ground_error.max()) * 1000, 4),
        "ground_error_frames": [int(f) for f in played.frames],
        "ground_errors_mm": [round(float(e) * 1000, 4) for e in played.ground_error],  # one per frame above
        "playback": {"verify": played.verify, "frames_checked": len(played.frames), "frames": _spans(played.frames)},
        "distance_m": round(distance, 4),
        "mean_speed_m_s": round(distance / duration, 4) if duration > 0 else 0.0,
        "walks": dict(summary.walks),
        "left_out": list(summary.left_out),
        "notes": left_out_notes(summary.left_out),
        "ground_notes": list(summary.ground_notes),
        "strides_m": {k: None if v is None else round(v, 4) for k, v in summary.strides.items()},
        "contacts": summary.contacts,
        "contact_points": summary.points,
        "ray_casts_per_frame": round(summary.casts / len(frames), 2),
        "bake_seconds": round(summary.seconds, 3),
        "mode": "full" if "full" in placed.figures else "paper",
        "quality": placed.figures,
        "warnings": list(summary.warnings),
    }
    if summary.simplify:
        out["simplify"] = summary.simplify
    if summary.allowed_ground_error_mm is not None:
        out["allowed_ground_error_mm"] = summary.allowed_ground_error_mm
    return out
