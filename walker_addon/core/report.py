"""The bake report: one row per frame and a summary, as plain JSON-ready data."""

import numpy as np

from .contact import CONTACT_ROLES


def _range(a):
    return [round(float(np.min(a)), 3), round(float(np.max(a)), 3)]


def build_report(*, frames, theta, phi, w_fb, w_lr, ground, position, heading, offset, support, check_frames,
                 check_error, s,
                 fps, strides, seconds, casts, contacts_preset, action, warnings, planted, figures):
    th, ph = np.degrees(theta), np.degrees(phi)
    heading_deg = np.degrees(np.arctan2(heading[:, 1], heading[:, 0]))
    rows = [
        {
            "frame": int(f),
            "theta": round(float(th[i]), 4),
            "phi": round(float(ph[i]), 4),
            "w_fb": round(float(w_fb[i]), 5),
            "w_lr": round(float(w_lr[i]), 5),
            "position": [round(float(v), 5) for v in position[i]],
            "heading": round(float(heading_deg[i]), 3),
            "ground": [round(float(v), 5) for v in ground[i]],
            "body_offset": round(float(offset[i] - ground[i, 2]), 5),
            "support": CONTACT_ROLES[int(support[i])],
            "planted": [bool(planted[i, 0]), bool(planted[i, 1])],
        }
        for i, f in enumerate(frames)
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
