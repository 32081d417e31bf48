"""The one exception Walker raises for bad input; every front end turns it into a clear message."""


class WalkerError(Exception):
    """Bad input: the message names the object or value and says how to fix it."""


def frame_ranges(frames):
    """'3-7, 12' for the sorted integer frames given; keeps error messages short."""
    frames = sorted(int(f) for f in frames)
    spans, start = [], None
    for i, f in enumerate(frames):
        if start is None:
            start = f
        if i + 1 == len(frames) or frames[i + 1] != f + 1:
            spans.append(str(start) if start == f else f"{start}-{f}")
            start = None
    if len(spans) > 8:
        spans = spans[:8] + [f"... ({len(frames)} frames)"]
    return ", ".join(spans)
