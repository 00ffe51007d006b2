import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import pytest

# Families whose reference solves take well under a second: small benches for the language-model
# tests (scoring, evaluation, training) are drawn from these.
FAST_FAMILIES = ("footstep", "finger-selection", "footstep+ik", "multi-ik")


@pytest.fixture(scope="session")
def small_bench(tmp_path_factory) -> Path:
    """A bench of the fast families: the first 3 samples of the grpo (with sft) and eval splits."""
    from m3pdsl.bench.generate import generate_bench

    out = tmp_path_factory.mktemp("small_bench")
    generate_bench(
        out,
        0,
        workers=1,
        limit=3,
        families=FAST_FAMILIES,
        splits=("grpo", "eval"),
        progress=False,
        log=lambda *_: None,
    )
    return out
