"""Seeded random missions of the paper's eight compositions for `benchmarks/compositions.py`: moved to
`m3pdsl.bench.compositions`, re-exported here."""

from m3pdsl.bench.compositions import *  # noqa: F403
from m3pdsl.bench.compositions import __all__  # noqa: F401
