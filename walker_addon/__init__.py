"""Walker's add-on package: registration only. The bake itself is `walker_addon.bake.bake`."""

# Registered in this order; the UI modules join here with issue 3.
MODULES = ()


def register():
    for module in MODULES:
        module.register()


def unregister():
    for module in reversed(MODULES):
        module.unregister()
