"""The bake pipeline: read -> course -> weights -> pose -> grounding -> feet -> write and verify -> report."""

from .bake import analyze, bake  # noqa: F401
from .settings import Result, Settings  # noqa: F401
