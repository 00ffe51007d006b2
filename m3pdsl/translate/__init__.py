"""Translators between missions and Python programs in the paper's format (the handbook's API)."""

from m3pdsl.translate.to_python import mission_to_program

__all__ = ["mission_to_program"]
