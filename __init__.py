"""Walker, a Blender extension: this package root only hands registration on to walker_addon."""

from .walker_addon import register, unregister  # noqa: F401
