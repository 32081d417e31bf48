"""A plot of a bake's report along the path: θ and φ, the two blend weights, and the grounding.

matplotlib is optional: Walker itself does not need it, so it is imported only here, when a plot is
asked for, and its absence is a WalkerError that says how to install it.
"""

import numpy as np

from walker_addon.core.errors import WalkerError

MISSING = "--plot needs matplotlib; pip install matplotlib into Blender's Python or the venv"


def require():
    """Raise the WalkerError that says how to get matplotlib, if it cannot be imported."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise WalkerError(MISSING) from None


def distance_along(report):
    """Metres walked at each frame, from the report's positions (horizontal, from the first frame)."""
    pos = np.array([row["position"] for row in report["frames"]], dtype=float)[:, :2]
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])


def write_plot(filepath, report, title=None, size=(9.0, 7.0), dpi=80):
    """Draw the report's θ, φ, w_fb, w_lr, body offset and checked ground error against the distance
    along the path, into a PNG at `filepath`."""
    try:
        from matplotlib.figure import Figure  # no pyplot: no backend, no display, no global state
    except ImportError:
        raise WalkerError(MISSING) from None

    rows, summary = report["frames"], report["summary"]
    if not rows:
        raise WalkerError("the report has no frames to plot")
    s = distance_along(report)
    col = {k: np.array([row[k] for row in rows], dtype=float) for k in ("theta", "phi", "w_fb", "w_lr", "body_offset")}
    frames = np.array([row["frame"] for row in rows])

    fig = Figure(figsize=size, dpi=dpi, layout="constrained")
    ax_slope, ax_weight, ax_ground = fig.subplots(3, 1, sharex=True)
    fig.suptitle(
        title
        or f"{summary.get('action', 'bake')}: {summary['frames']} frames, {summary.get('distance_m', s[-1]):.1f} m"
    )

    ax_slope.plot(s, col["theta"], label="θ along the path")
    ax_slope.plot(s, col["phi"], label="φ across it")
    ax_slope.axhline(0, color="0.6", lw=0.8)
    ax_slope.set_ylabel("slope (°)")
    ax_slope.legend(loc="upper right", fontsize="small")

    ax_weight.plot(s, col["w_fb"], label="w_fb = min(|tan θ|, 1)")
    ax_weight.plot(s, col["w_lr"], label="w_lr = min(|tan φ|, 1)")
    ax_weight.set_ylim(-0.05, 1.05)
    ax_weight.set_ylabel("weight")
    ax_weight.legend(loc="upper right", fontsize="small")

    _grounding(ax_ground, s, col["body_offset"], frames, summary)
    for ax in (ax_slope, ax_weight, ax_ground):
        ax.grid(True, color="0.9")
    fig.savefig(filepath, format="png")


def _grounding(ax, s, offset, frames, summary):
    """The body offset along the path, and the ground error Blender measured on the checked frames."""
    ax.plot(s, offset * 1000, color="tab:green", label="armature origin over the ground under it (mm)")
    ax.set_ylabel("body offset (mm)")
    ax.set_xlabel("distance along the path (m)")
    checked = summary.get("ground_error_frames") or []
    errors = summary.get("ground_errors_mm")
    if not checked:
        ax.legend(loc="upper right", fontsize="small")
        return
    at = np.searchsorted(frames, checked).clip(0, len(frames) - 1)
    err_ax = ax.twinx()
    if errors is not None and len(errors) == len(checked):
        err_ax.plot(s[at], errors, "o", color="tab:red", ms=4, label="ground error, Blender-checked (mm)")
    else:  # an older report: only the worst figure over the checked frames
        worst = np.full(len(at), summary["worst_ground_error_mm"])
        err_ax.plot(s[at], worst, "_", color="tab:red", ms=8, label="worst ground error over the checked frames (mm)")
    err_ax.set_ylabel("ground error (mm)", color="tab:red")
    err_ax.set_ylim(0, max(1.0, float(summary["worst_ground_error_mm"]) * 1.2))
    lines, more = ax.get_legend_handles_labels(), err_ax.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="upper right", fontsize="small")
