"""Where Walker's presets are: the repository's (and the extension's) top-level ``presets/`` folder."""

import os

PRESETS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "presets")


def preset_path(*parts):
    """The path of a file or folder under ``presets/``."""
    return os.path.join(PRESETS, *parts)
