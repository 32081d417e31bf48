"""Walker's add-on package: registration only. The bake itself is `walker_addon.bake.bake`."""

# Registered in this order and unregistered in reverse: settings first, then operators, then panels.
_MODULES = ("props", "operators", "panels")


def _modules():
    import importlib

    return [importlib.import_module(f".ui.{name}", __name__) for name in _MODULES]


def register():
    for module in _modules():
        module.register()


def unregister():
    for module in reversed(_modules()):
        module.unregister()
