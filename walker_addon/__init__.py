"""Walker's add-on package: registration only. The bake itself is `walker_addon.pipeline.bake`."""

import importlib

# Registered in this order and unregistered in reverse: settings first, the live preview's handlers,
# then operators, then panels.
_MODULES = ("props", "live", "operators", "panels")


def _modules(names=_MODULES):
    return [importlib.import_module(f".ui.{name}", __name__) for name in names]


def register():
    for module in _modules():
        module.register()


def unregister():
    for module in reversed(_modules()):
        module.unregister()


def register_settings():
    """Only the settings on armature objects (`Object.walker`), which the command line reads."""
    _modules(("props",))[0].register()


def unregister_settings():
    _modules(("props",))[0].unregister()
