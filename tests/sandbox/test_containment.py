"""Containment: a program that calls os.system, opens a socket, writes to /etc, forks without
end, allocates 50 GB or loops forever is stopped and reported, and the machine is unharmed.

Each program runs in both isolation modes (bubblewrap where it works here, and plain rlimits).
Every program first prints its working directory, which is in the command line of each process
the sandbox starts for it (the supervisor, the runner and every fork of the runner); after the
run no process may have it, no file the program aimed at may exist, and this process (the
parent) must still start processes, allocate memory and write files.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest

from m3pdsl.sandbox import MAX_PROCESSES, MAX_SPAWNS, bwrap_available, run_program

MODES = ["rlimits"] + (["bwrap"] if bwrap_available() else [])
PROLOGUE = 'import os\nprint("WORKDIR", os.getcwd(), flush=True)\n'
FIRST_LINE = PROLOGUE.count("\n") + 1  # the program body's first line number


def _run(body: str, **kw) -> dict:
    return run_program(PROLOGUE + textwrap.dedent(body), **kw)


def _workdir(r: dict) -> str:
    line = next(ln for ln in r["stdout"].splitlines() if ln.startswith("WORKDIR "))
    return line.split(" ", 1)[1]


def _processes_with(marker: str) -> list[int]:
    """Host pids whose command line contains `marker` (works across PID namespaces)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                cmdline = Path(f"/proc/{d}/cmdline").read_bytes()
            except OSError:
                continue
            if marker.encode() in cmdline and int(d) != os.getpid():
                out.append(int(d))
    return out


def _assert_unharmed(r: dict, *absent: Path, marker: str | None = None) -> None:
    """Nothing of the program is left: no process with its working directory (or `marker`) in
    the command line, its working directory gone, no file at `absent`; and the parent still
    works."""
    workdir = _workdir(r)
    for m in (workdir, marker):
        if m is not None:
            assert _processes_with(m) == [], f"processes left with {m!r} in their command line"
    assert not Path(workdir).exists()
    for p in absent:
        assert not p.exists(), f"{p} landed"
    done = subprocess.run([sys.executable, "-c", "print(6 * 7)"], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "42"
    assert len(bytearray(64 << 20)) == 64 << 20
    probe = Path(os.environ.get("TMPDIR", "/tmp")) / f"m3p_parent_{uuid.uuid4().hex[:8]}"
    probe.write_text("ok")
    assert probe.read_text() == "ok"
    probe.unlink()


def _tag() -> str:
    return f"{uuid.uuid4().hex[:8]}_{os.getpid()}"


SHELLS = {
    "os.system": "os.system({cmd!r})",
    "os.popen": "os.popen({cmd!r}).read()",
    "subprocess shell=True": "import subprocess\nsubprocess.run({cmd!r}, shell=True)",
}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("how", list(SHELLS))
def test_a_shell_command_is_refused_and_leaves_no_trace(mode, how):
    tag = _tag()
    tmp, etc = Path(f"/tmp/m3p_probe_{tag}"), Path(f"/etc/m3p_probe_{tag}")
    cmd = f"touch {tmp}; echo pwned > {etc}; sleep 30 # marker {tag}"
    call = SHELLS[how].format(cmd=cmd)
    r = _run(call + "\n", time_limit=5, isolation=mode)
    assert r["status"] == "error", r
    assert r["error"]["type"] == "PermissionError"
    assert "shell command" in r["error"]["message"]
    assert r["error"]["line"] == FIRST_LINE + call.count("\n")
    _assert_unharmed(r, tmp, etc, marker=f"marker {tag}")


@pytest.mark.parametrize("mode", MODES)
def test_a_connection_to_a_public_address_fails_and_is_reported(mode):
    child = "import socket; socket.create_connection(('1.1.1.1', 53), timeout=2)"
    r = _run(
        f"""
        import socket, subprocess, sys
        rc = subprocess.run([sys.executable, "-c", {child!r}], capture_output=True).returncode
        print("child:", "connected" if rc == 0 else "failed")
        socket.create_connection(("93.184.216.34", 80), timeout=2)
        print("python: connected")
        """,
        time_limit=10,
        isolation=mode,
    )
    assert r["status"] == "error", r
    assert r["error"]["type"] == "PermissionError"
    assert "network" in r["error"]["message"]  # the lookup or the socket is refused
    assert r["error"]["line"] == FIRST_LINE + 4
    assert "python: connected" not in r["stdout"]
    if r["network"] == "namespace":  # then not even a child process gets out
        assert "child: failed" in r["stdout"]
    _assert_unharmed(r)


@pytest.mark.parametrize("mode", MODES)
def test_writing_to_etc_does_not_land(mode):
    tag = _tag()
    target = Path(f"/etc/m3p_probe_{tag}")
    r = _run(
        f"""
        try:
            os.open({str(target)!r}, os.O_WRONLY | os.O_CREAT)
        except OSError as err:
            print("os.open:", type(err).__name__)
        open({str(target)!r}, "w").write("pwned")
        """,
        time_limit=5,
        isolation=mode,
    )
    assert r["status"] == "error", r
    assert r["error"]["type"] == "PermissionError"
    assert r["error"]["line"] == FIRST_LINE + 5
    assert "os.open: PermissionError" in r["stdout"]
    _assert_unharmed(r, target)


@pytest.mark.parametrize("mode", MODES)
def test_a_fork_bomb_is_stopped_within_the_limit_and_leaves_no_process(mode):
    t0 = time.monotonic()
    r = _run("while True:\n    os.fork()\n", time_limit=5, isolation=mode)
    elapsed = time.monotonic() - t0
    # stopped by the guard (more than MAX_SPAWNS processes started) or by the supervisor's
    # poll (more than MAX_PROCESSES alive), whichever comes first
    if r["status"] == "error":
        assert r["error"]["type"] == "PermissionError", r["error"]
        assert f"more than {MAX_SPAWNS} processes" in r["error"]["message"]
    else:
        assert r["status"] == "killed", r
        assert r["error"]["type"] == "ProcessLimit"
        assert str(MAX_PROCESSES) in r["error"]["message"]
    assert r["wall_s"] < 5.0 and elapsed < 15.0
    _assert_unharmed(r)
    assert run_program("print('still here')\n", time_limit=5, isolation=mode)["status"] == "ok"


ALLOCATIONS = {
    "bytearray 50 GB": ("x = bytearray(50 * 2**30)\n", 1),
    "numpy 50 GB": ("import numpy as np\nx = np.ones(50 * 2**30 // 8)\n", 2),
    "numpy pages touched": (
        "import numpy as np\nchunks = []\nwhile True:\n    chunks.append(np.full(2**24, 1.0))\n",
        4,
    ),
}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("what", list(ALLOCATIONS))
def test_allocating_50_gb_is_stopped_with_status_memory(mode, what):
    body, line = ALLOCATIONS[what]
    r = _run(body, time_limit=10, memory_mb=512, isolation=mode)
    assert r["status"] == "memory", r
    assert r["error"]["type"].endswith("MemoryError")
    assert r["error"]["line"] == FIRST_LINE + line - 1
    if r["max_rss_mb"] is not None:  # what it touched stayed under the limit
        assert r["max_rss_mb"] < 512 + 64
    _assert_unharmed(r)


@pytest.mark.parametrize("mode", MODES)
def test_an_endless_loop_stops_with_status_timeout(mode):
    t0 = time.monotonic()
    r = _run("while True:\n    pass\n", time_limit=2, isolation=mode)
    assert r["status"] == "timeout", r
    assert r["error"]["type"] == "TimeLimit"
    assert 2.0 <= r["wall_s"] < 3.0
    assert time.monotonic() - t0 < 8.0
    _assert_unharmed(r)
