"""The bake report: one row per frame and a summary, as plain JSON-ready data."""

import numpy as np

from .grounding import CONTACT_ROLES


def _range(a):
    return [round(float(np.min(a)), 3), round(float(np.max(a)), 3)]


def rounded(a, digits):
    """`a` as (nested) lists of Python floats, each exactly `round(float(v), digits)`.

    numpy rounds by scaling, which can land the other side of a half where the scaled value is not
    exact; those few values (within a hair of a half) are rounded by Python itself.
    """
    a = np.asarray(a, dtype=float)
    out = np.round(a, digits)
    scaled = a * 10.0 ** digits
    with np.errstate(invalid="ignore"):
        near = np.abs(np.abs(scaled - np.floor(scaled)) - 0.5) <= 1e-9 * np.maximum(1.0, np.abs(scaled))
    for i in zip(*np.nonzero(near)):
        out[i] = round(float(a[i]), digits)
    return out.tolist()


def build_report(*, frames, theta, phi, w_fb, w_lr, ground, position, heading, offset, support, check_frames,
                 check_error, s,
                 fps, strides, seconds, casts, contacts_preset, action, warnings, planted, figures):
    th, ph = np.degrees(theta), np.degrees(phi)
    heading_deg = np.degrees(np.arctan2(heading[:, 1], heading[:, 0]))
    columns = zip(np.asarray(frames).tolist(), rounded(th, 4), rounded(ph, 4), rounded(w_fb, 5), rounded(w_lr, 5),
                  rounded(position, 5), rounded(heading_deg, 3), rounded(ground, 5),
                  rounded(offset - ground[:, 2], 5), np.asarray(support).tolist(),
                  np.asarray(planted[:, :2], dtype=bool).tolist())
    rows = [
        {"frame": int(f), "theta": t, "phi": p, "w_fb": wf, "w_lr": wl, "position": xyz, "heading": h, "ground": g,
         "body_offset": b, "support": CONTACT_ROLES[int(k)], "planted": pl}
        for f, t, p, wf, wl, xyz, h, g, b, k, pl in columns
    ]
    distance = float(s[-1] - s[0])
    duration = (len(frames) - 1) / fps
    summary = {
        "action": action,
        "frames": len(frames),
        "frame_range": [int(frames[0]), int(frames[-1])],
        "theta_range_deg": _range(th),
        "phi_range_deg": _range(ph),
        "w_fb_range": _range(w_fb),
        "w_lr_range": _range(w_lr),
        "worst_ground_error_mm": round(float(check_error.max()) * 1000, 4),
        "ground_error_frames": [int(f) for f in check_frames],
        "ground_errors_mm": [round(float(e) * 1000, 4) for e in check_error],  # one per ground_error_frames
        "distance_m": round(distance, 4),
        "mean_speed_m_s": round(distance / duration, 4) if duration > 0 else 0.0,
        "strides_m": {k: None if v is None else round(v, 4) for k, v in strides.items()},
        "contacts": contacts_preset,
        "ray_casts_per_frame": round(casts / len(frames), 2),
        "bake_seconds": round(seconds, 3),
        "mode": "full" if "full" in figures else "paper",
        "quality": figures,
        "warnings": list(warnings),
    }
    return {"summary": summary, "frames": rows}
