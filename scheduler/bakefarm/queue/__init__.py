"""The farm's durable job queue: models, migrations and the one job state machine.

``bakefarm.queue.machine.Farm`` is the only code that changes job and bake
states (docs/farm.md).
"""

from .machine import Conflict, Farm, FarmConfig, FarmError, Forbidden, Invalid, NotFound

__all__ = ["Farm", "FarmConfig", "FarmError", "Conflict", "Forbidden", "NotFound", "Invalid"]
