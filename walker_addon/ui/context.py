"""What the operators and panels share: the armature they work on, and how an operator reports bad input."""

import functools

from ..core.errors import WalkerError


def active_armature(context):
    """The active object if it is an armature, else None."""
    ob = context.active_object
    return ob if ob is not None and ob.type == "ARMATURE" else None


def reports_errors(execute):
    """An operator's execute() that reports a WalkerError it raises as an ERROR and cancels."""

    @functools.wraps(execute)
    def run(self, context):
        try:
            return execute(self, context)
        except WalkerError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}

    return run
