"""Seeded random UAV missions for `benchmarks/uav.py`: moved to `m3pdsl.bench.uav`, re-exported here."""

from m3pdsl.bench.uav import *  # noqa: F403
from m3pdsl.bench.uav import __all__, _box_distance, _candidates, _r  # noqa: F401
