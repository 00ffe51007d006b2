"""The `m3p` command as a user meets it: exit codes, text and JSON diagnostics, fmt modes, schema."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from m3pdsl.cli import main

EXAMPLE = Path(__file__).parent.parent / "examples" / "uav_ik_handoff.m3p"

BAD = """workspace [-3, 3] x [-3, 3]
agent drone : uav { start (1, 1) goal (2, 2) segmnts 12 }
agent arm : arm { links [0.5] base (0, 0) target (2, 2) }
"""


def run(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "m3pdsl", *args], input=stdin, capture_output=True, text=True
    )


def test_check_ok_example():
    proc = run("check", str(EXAMPLE))
    assert proc.returncode == 0, proc.stderr
    assert "ok: drone (uav), arm (arm)" in proc.stdout


def test_check_reports_every_error_with_location(tmp_path):
    f = tmp_path / "bad.m3p"
    f.write_text(BAD)
    proc = run("check", str(f))
    assert proc.returncode == 1
    assert f"{f}:2:46: error[E203]: uav `drone` takes no parameter `segmnts`" in proc.stderr
    assert "did you mean `segments`?" in proc.stderr
    assert f"{f}:3:50: error[E407]" in proc.stderr
    assert "2 errors" in proc.stderr
    # the source line is shown with the span underlined
    assert "^^^^^^^" in proc.stderr


def test_check_json(tmp_path):
    f = tmp_path / "bad.m3p"
    f.write_text(BAD)
    proc = run("check", "--format", "json", str(f))
    assert proc.returncode == 1
    report = json.loads(proc.stdout)
    assert report["ok"] is False
    codes = [(d["code"], d["line"], d["column"]) for d in report["diagnostics"]]
    assert ("E203", 2, 46) in codes
    first = report["diagnostics"][0]
    assert {"message", "hint", "severity", "source_line", "end_column"} <= set(first)


def test_check_stdin_and_emit_ir():
    proc = run("check", "--format", "json", "--emit-ir", "-", stdin=EXAMPLE.read_text())
    assert proc.returncode == 0
    report = json.loads(proc.stdout)
    assert report["ir"]["agents"][1]["base"] == {"name": "handoff", "quantity": None}


def test_unreadable_file_is_usage_error(tmp_path):
    proc = run("check", str(tmp_path / "missing.m3p"))
    assert proc.returncode == 2
    assert "cannot read" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_fmt_check_and_in_place(tmp_path):
    f = tmp_path / "m.m3p"
    messy = "workspace [-3,3]x[-3,3]   # ws\nagent d:uav{start (0,0) goal(1.50,1)}\n"
    f.write_text(messy)
    assert main(["fmt", "--check", str(f)]) == 1
    assert main(["fmt", "-i", str(f)]) == 0
    text = f.read_text()
    assert text == (
        "workspace [-3, 3] x [-3, 3]  # ws\nagent d : uav {\n  start (0, 0)\n  goal (1.5, 1)\n}\n"
    )
    assert main(["fmt", "--check", str(f)]) == 0


def test_fmt_refuses_syntax_errors(tmp_path, capsys):
    f = tmp_path / "m.m3p"
    f.write_text("workspace [0, 1] x [0, 1]\nagent a : uav {\n")
    assert main(["fmt", str(f)]) == 1
    assert "E103" in capsys.readouterr().err
    assert f.read_text().endswith("{\n")


def test_fmt_from_ir_json(tmp_path):
    proc = run("check", "--format", "json", "--emit-ir", str(EXAMPLE))
    ir_file = tmp_path / "m.json"
    ir_file.write_text(json.dumps(json.loads(proc.stdout)["ir"]))
    out = run("fmt", str(ir_file))
    assert out.returncode == 0
    again = run("check", "--format", "json", "--emit-ir", "-", stdin=out.stdout)
    assert json.loads(again.stdout)["ir"] == json.loads(proc.stdout)["ir"]


def test_fmt_bad_ir_json(tmp_path):
    f = tmp_path / "m.json"
    f.write_text('{"workspace": 3}')
    proc = run("fmt", str(f))
    assert proc.returncode == 1
    assert "E311" in proc.stderr and "workspace" in proc.stderr
    assert proc.stdout == ""


def test_schema(tmp_path):
    out = tmp_path / "schema.json"
    assert main(["schema", "--out", str(out)]) == 0
    schema = json.loads(out.read_text())
    assert schema["title"] == "Mission"
    assert {"UavAgent", "ArmAgent", "BipedAgent", "FingersAgent", "GripperAgent"} <= set(
        schema["$defs"]
    )


@pytest.mark.parametrize("args", [[], ["solve-nothing"], ["check"]])
def test_bad_usage(args):
    proc = run(*args)
    assert proc.returncode == 2


def test_solvers_table_and_json():
    proc = run("solvers")
    assert proc.returncode == 0
    assert proc.stdout.splitlines()[0].split()[:3] == ["backend", "solver", "available"]
    assert any(line.split()[:3] == ["cvxpy", "highs", "full"] for line in proc.stdout.splitlines())
    rows = json.loads(run("solvers", "--format", "json").stdout)
    assert {"cvxpy", "pyomo"} <= {r["backend"] for r in rows}
