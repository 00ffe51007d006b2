"""The typed intermediate representation of missions."""

from m3pdsl.ir.models import *  # noqa: F403
from m3pdsl.ir.models import IR_VERSION, Mission, json_schema

__all__ = ["IR_VERSION", "Mission", "json_schema"]
