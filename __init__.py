"""Walker, a Blender extension: this package root only hands registration on to walker_addon."""

if __package__:  # pytest imports this file without a package when the checkout's folder is no Python name
    from .walker_addon import register, unregister  # noqa: F401
