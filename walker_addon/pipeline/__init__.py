"""The bake pipeline: read -> the walks -> course -> weights -> pose -> grounding -> feet -> write and
verify -> report."""

from .bake import analyze, bake  # noqa: F401
from .settings import Result, Settings  # noqa: F401
