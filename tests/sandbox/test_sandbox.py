"""The sandbox runs real programs in real subprocesses: limits, cleanup, confinement, reports."""

from __future__ import annotations

import json
import os
import socket
import textwrap
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from m3pdsl.cli import main
from m3pdsl.ir import models as ir
from m3pdsl.sandbox import bwrap_available, run_program, verify_result

MODES = ["rlimits"] + (["bwrap"] if bwrap_available() else [])


def _run(src: str, **kw) -> dict:
    return run_program(textwrap.dedent(src), **kw)


def _processes_with(marker: str) -> list[int]:
    """Host pids whose command line contains `marker` (works across PID namespaces)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                cmdline = Path(f"/proc/{d}/cmdline").read_bytes()
            except OSError:
                continue
            if marker.encode() in cmdline:
                out.append(int(d))
    return out


def test_plain_cvxpy_program_returns_its_solution():
    r = _run(
        """
        import cvxpy as cp
        x = cp.Variable(2, name="x")
        prob = cp.Problem(cp.Minimize(cp.sum_squares(x - [1.0, 2.0])), [x >= 0, x[1] <= 1.5])
        prob.solve(solver=cp.CLARABEL)
        print("value", round(prob.value, 4))
        """
    )
    assert r["status"] == "ok", r
    assert r["exit_code"] == 0 and r["error"] is None
    assert r["solve_status"] == "optimal"
    assert r["objective"] == pytest.approx(0.25, abs=1e-5)
    assert np.allclose(r["solution"]["x"], [1.0, 1.5], atol=1e-5)
    assert "value 0.25" in r["stdout"]
    assert r["isolation"] == MODES[-1]


@pytest.mark.parametrize("mode", MODES)
def test_a_plain_solve_of_a_milp_picks_no_unlicensed_solver(mode):
    # drake brings MOSEK, unlicensed, and CVXPY tries commercial solvers first by default
    r = _run(
        """
        import cvxpy as cp
        x = cp.Variable(3, integer=True, name="x")
        y = cp.Variable(name="y")
        prob = cp.Problem(cp.Minimize(cp.sum(x) + y), [x >= 0.5, x <= 4, y >= 1.5, x[0] + y >= 4])
        prob.solve()
        print(prob.solver_stats.solver_name)
        q = cp.Problem(cp.Minimize(cp.sum_squares(x - 1.7) + y), [y >= 0, x >= 0])
        q.solve()  # an MIQP
        print(q.solver_stats.solver_name)
        """,
        isolation=mode,
        time_limit=30,
    )
    assert r["status"] == "ok", r
    milp = r["solves"][0]
    assert milp["status"] == "optimal"
    assert milp["cost"] == pytest.approx(6.0, abs=1e-6)  # x1 = x2 = 1, x0 + y = 4
    x, y = np.asarray(milp["solution"]["x"]), milp["solution"]["y"]
    assert np.allclose(x[1:], [1, 1]) and x[0] + y == pytest.approx(4.0, abs=1e-6)
    assert r["solves"][1]["status"] == "optimal"
    assert np.allclose(r["solves"][1]["solution"]["x"], [2, 2, 2])
    assert r["stdout"].split() == ["HIGHS", "SCIP"]


@pytest.mark.parametrize("mode", MODES)
def test_infinite_loop_is_killed_at_the_time_limit(mode):
    t0 = time.monotonic()
    r = _run("while True:\n    pass\n", time_limit=1.0, isolation=mode)
    assert r["status"] == "timeout"
    assert r["error"]["type"] == "TimeLimit"
    assert 1.0 <= r["wall_s"] < 2.0
    assert time.monotonic() - t0 < 5.0


@pytest.mark.parametrize("mode", MODES)
def test_memory_hog_is_stopped(mode):
    r = _run(
        """
        chunks = []
        while True:
            chunks.append(bytearray(16 * 1024 * 1024))
        """,
        memory_mb=256,
        time_limit=10,
        isolation=mode,
    )
    assert r["status"] == "memory", r
    assert r["error"]["type"] == "MemoryError" and r["error"]["line"] == 4


@pytest.mark.parametrize("mode", MODES)
def test_spawned_and_forked_processes_do_not_outlive_the_limit(mode):
    marker = f"{uuid.uuid4().int % 10**6}.{os.getpid()}"
    r = _run(
        f"""
        import os, subprocess, sys, time
        sleeper = [sys.executable, "-c", "import time; time.sleep(1000)"]
        subprocess.Popen(sleeper + ["1{marker}"])
        if os.fork() == 0:
            os.setsid()  # leaves the process group: the subreaper still holds it
            if os.fork() == 0:
                os.execv(sys.executable, sleeper + ["2{marker}"])
            os._exit(0)
        time.sleep(0.3)
        print("spawned", flush=True)
        while True:
            pass
        """,
        time_limit=1.5,
        isolation=mode,
    )
    assert r["status"] == "timeout"
    assert "spawned" in r["stdout"]
    assert r["leftover_processes"] >= 2
    assert _processes_with(marker) == []


@pytest.mark.parametrize("mode", MODES)
def test_a_background_child_is_killed_when_the_program_ends(mode):
    marker = f"{uuid.uuid4().int % 10**6}.{os.getpid()}"
    r = _run(
        "import subprocess, sys\n"
        f"subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(1000)', '3{marker}'])\n",
        isolation=mode,
    )
    assert r["status"] == "ok"
    assert r["leftover_processes"] == 1
    assert _processes_with(marker) == []


@pytest.mark.parametrize("mode", MODES)
def test_writes_outside_the_working_directory_do_not_land(mode):
    tag = uuid.uuid4().hex[:8]
    outside, home = Path(f"/tmp/outside_xyz_{tag}"), Path.home() / f"x_{tag}"
    r = _run(
        f"""
        import os
        open(os.path.expanduser("~/x_{tag}"), "w").write("in the sandbox's home")
        assert os.path.exists(os.path.expanduser("~/x_{tag}"))
        print(os.getcwd() == os.path.expanduser("~") == os.environ["TMPDIR"])
        open("/tmp/outside_xyz_{tag}", "w").write("x")
        """,
        isolation=mode,
    )
    assert r["status"] == "error"
    assert r["error"]["type"] == "PermissionError" and r["error"]["line"] == 6
    assert "True" in r["stdout"]
    assert not outside.exists() and not home.exists()


def test_bwrap_confines_child_processes_writes_too():
    if "bwrap" not in MODES:
        pytest.skip("bubblewrap is not available here")
    tag = uuid.uuid4().hex[:8]
    # a child interpreter has no guard: only the sandbox's walls stop its writes
    child = (
        "import sys\n"
        "for p in sys.argv[1:]:\n"
        "    try:\n"
        "        open(p, 'w').write('x')\n"
        "        print('wrote', p)\n"
        "    except OSError as err:\n"
        "        print('refused', p, type(err).__name__)\n"
    )
    r = _run(
        f"""
        import subprocess, sys
        argv = [sys.executable, "-c", {child!r}, "/tmp/outside_{tag}", "/work/outside_{tag}"]
        subprocess.run(argv)
        """,
        isolation="bwrap",
    )
    assert r["status"] == "ok", r
    assert f"refused /work/outside_{tag}" in r["stdout"]
    assert not Path(f"/tmp/outside_{tag}").exists()  # its /tmp is its own
    assert not Path(f"/work/outside_{tag}").exists()


@pytest.mark.parametrize("mode", MODES)
def test_network_attempts_fail(mode):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    server.settimeout(0.1)
    port = server.getsockname()[1]
    try:
        r = _run(
            f"""
            import socket, subprocess, sys
            try:
                socket.create_connection(("127.0.0.1", {port}), timeout=2)
                print("python: connected")
            except OSError as err:
                print("python: refused", type(err).__name__)
            probe = "import socket; socket.create_connection(('127.0.0.1', {port}), timeout=2)"
            rc = subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode
            print("child:", "connected" if rc == 0 else "refused")
            """,
            isolation=mode,
        )
        assert r["status"] == "ok", r
        assert "python: refused PermissionError" in r["stdout"]
        if r["network"] == "namespace":  # then not even a child process gets out
            assert "child: refused" in r["stdout"]
            with pytest.raises(TimeoutError):
                server.accept()
    finally:
        server.close()


def test_without_bubblewrap_the_default_refuses_and_rlimits_says_it_is_weaker(
    tmp_path, monkeypatch, capsys
):
    from m3pdsl.sandbox import IsolationUnavailable, isolation

    prog = tmp_path / "prog.py"
    prog.write_text("print(6 * 7)\n")
    monkeypatch.setenv("PATH", str(tmp_path))  # no bwrap to be found, as on a machine without it
    isolation.bwrap_available.cache_clear()
    try:
        with pytest.raises(IsolationUnavailable, match="rlimits"):
            run_program("print(1)\n")
        with pytest.raises(IsolationUnavailable):
            run_program("print(1)\n", isolation="auto")  # no silent fallback any more
        assert main(["run-python", str(prog)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "bubblewrap" in err and "rlimits" in err
        assert main(["run-python", str(prog), "--isolation", "rlimits"]) == 0
        out = capsys.readouterr().out
        assert "weaker guarantees" in out
        r = run_program(str(prog), isolation="rlimits")
        assert r["status"] == "ok" and r["stdout"] == "42\n"
        assert r["isolation"] == "rlimits" and "weaker" in r["guarantees"]
    finally:
        isolation.bwrap_available.cache_clear()


def test_syntax_error_reports_the_line():
    r = _run("x = 1\ny = (\nprint(2)\n")
    assert r["status"] == "error"
    assert r["error"]["type"] == "SyntaxError" and r["error"]["line"] == 2


def test_runtime_error_reports_the_program_line():
    r = _run("def f():\n    return 1 / 0\n\nf()\n")
    assert r["error"] == {"type": "ZeroDivisionError", "message": "division by zero", "line": 2}
    assert "ZeroDivisionError" in r["stderr"]


def test_a_forged_report_is_not_trusted():
    r = _run(
        """
        import json, os
        json.dump({"version": 1, "solves": "all of them", "call_log": []}, open("report.json", "w"))
        os._exit(0)
        """
    )
    assert r["status"] == "error"
    assert "malformed" in r["error"]["message"] and r["solution"] is None


def test_cli_run_python_json(tmp_path, capsys):
    prog = tmp_path / "prog.py"
    prog.write_text("import sys\nprint('hello')\nsys.exit(3)\n")
    assert main(["run-python", str(prog), "--json", "--time-limit", "5"]) == 6
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "error" and out["exit_code"] == 3 and out["stdout"] == "hello\n"
    prog.write_text("while True:\n    pass\n")
    assert main(["run-python", str(prog), "--time-limit", "0.5"]) == 4
    assert "timeout" in capsys.readouterr().out


# --------------------------------------------------------------------------------------------
# mapping a program's solution back to the mission


def _line(a, b, n=3) -> list:
    """`n` cubic segments along the straight line a -> b (C0/C1/C2 continuous)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ts = np.linspace(0, 1, 3 * n + 1)
    pts = a + np.outer(ts, b - a)
    return [pts[3 * i : 3 * i + 4].tolist() for i in range(n)]


def _mission(goal2) -> ir.Mission:
    return ir.Mission(
        workspace=ir.Workspace(lower=[-3, -3], upper=[3, 3]),
        obstacles=[ir.Obstacle(name="wall", shape=ir.Box(lower=[-0.5, 1], upper=[0.5, 2]))],
        points=[ir.SharedPoint(name="meet")],
        agents=[
            ir.UavAgent(name="u1", start=[-2, -2], goal=ir.Ref(name="meet")),
            ir.UavAgent(name="u2", start=[2, -2], goal=goal2),
        ],
    )


def test_uav_control_points_from_two_solves_verify():
    solves = [
        {"source": "solve_problem", "status": "optimal", "cost": 1.0, "solution": s}
        for s in ({"C": _line([-2, -2], [0, 0]), "H": [[1.0]]}, {"C": _line([2, -2], [0, 0])})
    ]
    ver = verify_result({"solves": solves}, _mission(ir.Ref(name="meet")))
    assert ver["ok"] is True, ver
    assert ver["mapped"]["u1"] == "Bezier control points from solve 1: C"
    assert ver["mapped"]["meet"] == "the solved `u1.goal`"

    # the second UAV ends elsewhere: the coupling through the free point fails
    solves[1]["solution"] = {"C": _line([2, -2], [0.5, 0])}
    ver = verify_result({"solves": solves}, _mission(ir.Ref(name="meet")))
    assert ver["ok"] is False
    assert any(not c["ok"] and c["name"] == "goal" for c in ver["verdict"]["checks"])


def test_uav_mapping_refuses_to_guess():
    solves = [{"source": "solve_problem", "status": "optimal", "cost": 1.0, "solution": {}}]
    solves[0]["solution"] = {"C": _line([-2, -2], [0, 0])}
    ver = verify_result({"solves": solves}, _mission([0, 0]))
    assert ver["ok"] is False and "cannot tell which" in ver["reason"]
    assert ver["unmapped"].keys() == {"u1", "u2"}
    # named keys map without positions
    solves[0]["solution"] = {"C_u2": _line([2, -2], [0, 0]), "C_u1": _line([-2, -2], [0, 0])}
    ver = verify_result({"solves": solves}, _mission([0, 0]))
    assert ver["ok"] is True and ver["mapped"]["u2"].endswith("C_u2")


def test_the_parent_does_not_follow_links_the_program_leaves():
    secret = Path(__file__)  # any file outside the sandbox the parent can read
    r = _run(
        f"""
        import os
        os.remove("stdout.txt")
        os.symlink({str(secret)!r}, "stdout.txt")
        """
    )
    assert r["status"] == "ok"
    assert r["stdout"] == ""
