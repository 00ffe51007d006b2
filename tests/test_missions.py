"""Run the whole mission corpus against the outcomes its headers promise (the front end's part).

Valid missions (`expect: solved` / `infeasible`) must pass the checker with no error; invalid ones
must produce the stated error code at the stated position. Solving the valid ones is asserted by
the solver tests once the MIP back end exists.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from missions_corpus import FAMILIES, all_cases, load_case

from m3pdsl.compiler import run_front_end

CASES = all_cases()


@pytest.mark.parametrize("case", CASES, ids=[c.path.stem for c in CASES])
def test_mission_meets_its_header(case):
    res = run_front_end(case.source, str(case.path))
    errors = [d for d in res.diagnostics if d.is_error]
    if case.valid:
        assert res.ok, "\n".join(f"{d.code} {d.span}: {d.message}" for d in errors)
        return
    assert not res.ok
    found = [(d.code, d.span.line, d.span.column) for d in res.diagnostics if d.span]
    assert (case.code, case.line, case.column) in found, (
        f"expected {case.code} at {case.line}:{case.column}, got {found}"
    )


def test_every_family_has_a_valid_mission():
    families = {c.family for c in CASES if c.valid}
    assert set(FAMILIES) <= families, f"missing: {set(FAMILIES) - families}"


def test_corpus_has_at_least_30_invalid_missions():
    assert sum(not c.valid for c in CASES) >= 30


def test_headers_are_well_formed(tmp_path):
    bad = tmp_path / "x.m3p"
    bad.write_text("# family: uav\n# expect: maybe\nworkspace [0, 1] x [0, 1]\n")
    with pytest.raises(ValueError):
        load_case(bad)


@pytest.mark.parametrize(
    "case",
    [c for c in CASES if c.valid][:3] + [c for c in CASES if not c.valid][:3],
    ids=lambda c: c.path.stem,
)
def test_cli_check_exit_status(case):
    proc = subprocess.run(
        [sys.executable, "-m", "m3pdsl", "check", str(case.path)], capture_output=True, text=True
    )
    assert proc.returncode == (0 if case.valid else 1), proc.stderr
    if not case.valid:
        assert f"error[{case.code}]" in proc.stderr
        assert f":{case.line}:{case.column}:" in proc.stderr
