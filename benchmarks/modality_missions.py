"""Seeded random arm, biped, fingers and gripper missions for `benchmarks/modalities.py`: moved to
`m3pdsl.bench.modalities`, re-exported here."""

from m3pdsl.bench.modalities import *  # noqa: F403
from m3pdsl.bench.modalities import __all__, _boxes, _chain_clear, _polygon  # noqa: F401
