"""benchmarks/uav.py --scaling: the series vary one size alone, pass the checker, have no
objective; two small sizes of one axis solved through `main` (real solves)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "uav.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_uav_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_series_vary_one_size_alone(bench):
    for axis, sizes in bench.SCALING_SIZES.items():
        gms = [bench.scaling_mission(axis, n, 0) for n in sizes]  # each passed the checker
        for gm in gms:
            m = gm.mission
            assert m.objective is None and not m.points and not m.couplings
        size_of = {
            "obstacles": lambda g: g.n_obstacles,
            "uavs": lambda g: g.n_uavs,
            "segments": lambda g: g.mission.agents[0].segments,
            "instructions": lambda g: len(g.mission.agents[0].instructions[0].sequence),
        }[axis]
        got = [size_of(g) for g in gms]
        assert got == list(sizes), axis
        if axis != "obstacles":  # the world stays fixed
            assert len({tuple(map(str, g.mission.obstacles)) for g in gms}) == 1, axis
        if axis == "uavs":  # k UAVs are the first k of the largest series
            big = gms[-1].mission.agents
            for g in gms:
                assert g.mission.agents == big[: g.n_uavs]
    assert (
        bench.scaling_mission("obstacles", 8, 0).text
        == bench.scaling_mission("obstacles", 8, 0).text
    )
    sides = [bench.scaling_side(n) for n in bench.SCALING_SIZES["obstacles"]]
    assert sides == sorted(sides)


def test_loglog_slope(bench):
    assert bench.loglog_slope([1, 2, 4], [3.0, 12.0, 48.0]) == pytest.approx(2.0)
    assert bench.loglog_slope([8], [1.0]) is None


def test_scaling_main_on_two_small_sizes(bench, monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(bench.SCALING_SIZES, "obstacles", (2, 4))
    out = tmp_path / "scaling.json"
    args = ["--scaling", "--scaling-axes", "obstacles", "--time-limit", "10", "--no-warmup"]
    assert bench.main([*args, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "total = text to verdict" in text
    assert "log-log slope" in text and "every size verified" in text
    doc = json.loads(out.read_text())
    assert doc["config"]["axes"] == ["obstacles"] and doc["config"]["sizes"]["obstacles"] == [2, 4]
    ax = doc["scaling"]["obstacles"]
    assert [r["size"] for r in ax["rows"]] == [2, 4]
    assert all(r["verified"] for r in ax["rows"]), ax["rows"]
    assert ax["not_verified"] == [] and ax["slope"] is not None
