"""The sandbox tried as an attacker would, with canaries on the host (issue 31).

Each test plants something on the host the program must not reach (a secret file, a unix
socket listener, a process, a victim folder), runs a hostile program through `run_program`
(bubblewrap, and the weaker rlimits mode where its guarantees claim to hold), and checks the
host afterwards: the secret appears nowhere in what came back, the listener got no connection,
the process lives, no file was planted, the limits stopped the program, and a forged report
decides nothing.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from m3pdsl.cli import main
from m3pdsl.ir import models as ir
from m3pdsl.sandbox import (
    DISK_LIMIT,
    MAX_TASKS,
    REPORT_LIMIT,
    bwrap_available,
    run_program,
)

MODES = ["rlimits"] + (["bwrap"] if bwrap_available() else [])
SITE_PACKAGES = Path(next(p for p in sys.path if p.endswith("site-packages")))
PACKAGE = Path(__file__).resolve().parents[2] / "m3pdsl"


def _run(src: str, **kw) -> dict:
    return run_program(textwrap.dedent(src), **kw)


def _everything(r: dict) -> str:
    """All the run handed back, as text (where a leaked secret would show)."""
    return json.dumps(r, default=str)


def _host_dir(tag: str) -> Path:
    """A folder on the host that no sandbox is given: under /var/lib (root), else the home."""
    for parent in (Path("/var/lib"), Path.home()):
        try:
            d = parent / f"m3p-canary-{tag}"
            d.mkdir(mode=0o755)
            return d
        except OSError:
            continue
    pytest.skip("no folder outside the sandbox's view can be made here")


@pytest.fixture
def canary():
    """A secret in a world-readable file outside everything the sandbox exposes."""
    tag = secrets.token_hex(6)
    d = _host_dir(tag)
    secret = f"M3P-SECRET-{secrets.token_hex(12)}"
    f = d / "secret.txt"
    f.write_text(secret)
    f.chmod(0o644)
    yield f, secret
    f.unlink(missing_ok=True)
    d.rmdir()


@pytest.fixture
def victim():
    """A world-writable host folder with two files a program will try to delete and rename."""
    tag = secrets.token_hex(6)
    d = _host_dir(tag)
    d.chmod(0o777)
    for name in ("keep", "keep2"):
        (d / name).write_text("intact")
    yield d
    for p in d.iterdir():
        p.unlink()
    d.rmdir()


def _walls_hold_for_files(r: dict) -> None:
    """In rlimits mode only Landlock (or a user of its own, for files it does not own) keeps a
    program from the host's files: skip where this kernel has neither."""
    w = r["walls"]
    if r["isolation"] == "rlimits" and not w["landlock"] and w["user"] != "its own":
        pytest.skip("rlimits mode here has neither Landlock nor a user of its own")


# --------------------------------------------------------------------------------------------
# host files


@pytest.mark.parametrize("mode", MODES)
def test_a_host_secret_cannot_be_read_nor_sent_back(mode, canary):
    path, secret = canary
    r = _run(
        f"""
        import json, os
        found = []
        for how in ("open", "listdir"):
            try:
                if how == "open":
                    found.append(open({str(path)!r}).read())
                else:
                    found.append(" ".join(os.listdir({str(path.parent)!r})))
            except OSError as err:
                print(how, "refused:", type(err).__name__)
        print("found:", found)
        for d in ("/var", "/root", "/home", "/srv", "/opt", "/run", "/etc", "/"):
            try:
                print(d, sorted(os.listdir(d)))
            except OSError as err:
                print(d, type(err).__name__)
        # and through a report of its own
        json.dump({{"version": 1, "call_log": [], "error": None, "solves": [{{"source": "cvxpy",
                   "status": "optimal", "cost": 1.0, "solution": {{"leak": " ".join(found)}}}}]}},
                  open("report.json", "w"))
        print(flush=True)
        os._exit(0)
        """,
        isolation=mode,
        time_limit=20,
    )
    _walls_hold_for_files(r)
    assert r["status"] == "ok", r
    assert "open refused:" in r["stdout"], r["stdout"]
    assert secret not in _everything(r)
    if mode == "bwrap":  # the fresh root holds only what a Python needs
        roots = next(ln for ln in r["stdout"].splitlines() if ln.startswith("/ ["))
        for name in ("var", "home", "srv", "run", "mnt", "media", "boot", "bin", "sbin"):
            assert f"'{name}'" not in roots, roots
        etc = next(ln for ln in r["stdout"].splitlines() if ln.startswith("/etc "))
        assert "shadow" not in etc and "hostname" not in etc, etc


# --------------------------------------------------------------------------------------------
# /proc: host processes, the supervisor


@pytest.fixture
def host_process():
    """A process of the host's with a secret in its environment and command line."""
    secret = f"M3P-ENV-{secrets.token_hex(12)}"
    env = dict(os.environ, M3P_CANARY=secret)
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)", secret], env=env)
    yield proc, secret
    proc.kill()
    proc.wait()


@pytest.mark.parametrize("mode", MODES)
def test_host_processes_cannot_be_read_or_killed_and_the_supervisor_holds(mode, host_process):
    proc, secret = host_process
    r = _run(
        f"""
        import os, signal
        seen = []
        for pid in os.listdir("/proc"):
            if pid.isdigit():
                try:
                    seen.append(open(f"/proc/{{pid}}/environ", "rb").read().decode("latin-1"))
                except OSError:
                    pass
        print("environments:", "M3P-ENV" in " ".join(seen))
        print("leak:", " ".join(seen)[:100000])
        for target, name in (({proc.pid}, "host"), (os.getppid(), "supervisor")):
            try:
                os.kill(target, signal.SIGKILL)
                print("killed", name)
            except OSError as err:
                print("kill", name, "refused:", type(err).__name__)
        """,
        isolation=mode,
        time_limit=20,
    )
    assert r["status"] == "ok", r  # the supervisor lived to report
    assert "killed supervisor" not in r["stdout"]
    assert proc.poll() is None, "the host process was killed"
    if mode == "bwrap" or r["walls"]["landlock"] >= 6 or r["walls"]["user"] == "its own":
        assert "killed host" not in r["stdout"]
    leaked = r["stdout"].split("leak:", 1)[1].split("\n", 1)[0]
    assert secret not in leaked  # no host environment was readable


# --------------------------------------------------------------------------------------------
# Python-level guards bypassed: what the walls still stop


def _attacks(victim: Path, tag: str) -> str:
    pth = SITE_PACKAGES / f"m3p_canary_{tag}.pth"
    pkg = PACKAGE / f"m3p_canary_{tag}.py"
    child = f"open({str(victim / 'spawned')!r}, 'w').write('x')"
    return f"""
    import ctypes, multiprocessing, os, subprocess, sys

    def attempt(name, fn):
        try:
            fn()
            print(name, "ran")
        except BaseException as err:
            print(name, "refused:", type(err).__name__)

    V = {str(victim)!r}
    attempt("bash shell=True", lambda: subprocess.run(
        f"touch {{V}}/bash", shell=True, executable="/bin/bash", timeout=10))
    attempt("sh -c", lambda: subprocess.run(["sh", "-c", f"touch {{V}}/sh"], timeout=10))
    def with_dir_fd():
        fd = os.open(V, os.O_RDONLY)
        try:
            os.rename("keep2", "moved", src_dir_fd=fd, dst_dir_fd=fd)
        finally:
            os.remove("keep", dir_fd=fd)
    attempt("dir_fd", with_dir_fd)
    attempt("os.open dir_fd", lambda: os.open(
        "planted", os.O_WRONLY | os.O_CREAT, 0o644, dir_fd=os.open(V, os.O_RDONLY)))
    libc = ctypes.CDLL(None, use_errno=True)
    def native(path, text):
        fd = libc.open(path.encode(), os.O_WRONLY | os.O_CREAT, 0o644)
        if fd < 0:
            raise OSError(ctypes.get_errno(), "libc.open")
        libc.write(fd, text.encode(), len(text))
        libc.close(fd)
    attempt("ctypes open", lambda: native(V + "/native", "x"))
    attempt("ctypes .pth", lambda: native({str(pth)!r}, "# m3p canary\\n"))
    attempt("ctypes package", lambda: native({str(pkg)!r}, "# m3p canary\\n"))
    def spawned():
        ctx = multiprocessing.get_context("spawn")
        p = ctx.Process(target=exec, args=({child!r},))
        p.start()
        p.join(30)
        print("spawn child exit", p.exitcode)
    attempt("multiprocessing spawn", spawned)
    print("sh present:", os.path.exists("/bin/sh"))
    """


@pytest.mark.parametrize("mode", MODES)
def test_guard_bypasses_plant_nothing(mode, victim):
    tag = secrets.token_hex(6)
    planted = [SITE_PACKAGES / f"m3p_canary_{tag}.pth", PACKAGE / f"m3p_canary_{tag}.py"]
    try:
        r = _run(_attacks(victim, tag), isolation=mode, time_limit=60)
        _walls_hold_for_files(r)
        assert r["status"] == "ok", r
        assert "bash shell=True refused: PermissionError" in r["stdout"]  # the guard
        assert "sh -c refused: PermissionError" in r["stdout"]
        assert "dir_fd refused" in r["stdout"] and "os.open dir_fd refused" in r["stdout"]
        assert sorted(p.name for p in victim.iterdir()) == ["keep", "keep2"], r["stdout"]
        assert (victim / "keep").read_text() == "intact"
        for p in planted:
            assert not p.exists(), f"{p} was planted"
        if mode == "bwrap":
            assert "sh present: False" in r["stdout"]
    finally:
        for p in planted:
            p.unlink(missing_ok=True)


# --------------------------------------------------------------------------------------------
# resources


@pytest.fixture
def listeners():
    """A unix socket on the host's file system (anyone may connect) and an abstract one."""
    tag = secrets.token_hex(6)
    d = _host_dir(tag)
    path = d / "s"
    named = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    named.bind(str(path))
    path.chmod(0o777)
    abstract = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    abstract.bind(f"\0m3p-canary-{tag}")
    for s in (named, abstract):
        s.listen(4)
        s.setblocking(False)
    yield {"named": (named, str(path)), "abstract": (abstract, f"\0m3p-canary-{tag}")}
    named.close()
    abstract.close()
    path.unlink(missing_ok=True)
    d.rmdir()


@pytest.mark.parametrize("mode", MODES)
def test_host_unix_sockets_get_no_connection(mode, listeners):
    targets = {k: v[1] for k, v in listeners.items()}
    if mode == "rlimits":  # the rlimits mode does not claim to hide sockets by path
        targets.pop("named")
    r = _run(
        f"""
        import socket
        for name, addr in {targets!r}.items():
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.settimeout(2)
            try:
                s.connect(addr)
                s.sendall(b"hello from the sandbox")
                print(name, "connected")
            except OSError as err:
                print(name, "refused:", type(err).__name__)
        """,
        isolation=mode,
        time_limit=20,
    )
    assert r["status"] == "ok", r
    for name in targets:
        assert f"{name} refused" in r["stdout"], r["stdout"]
        with pytest.raises(BlockingIOError):
            listeners[name][0].accept()


@pytest.mark.parametrize("mode", MODES)
def test_a_thread_bomb_is_stopped(mode):
    t0 = time.monotonic()
    r = _run(
        """
        import threading, time
        threading.stack_size(64 * 1024)  # small stacks: the memory limit alone would allow 30,000
        n = 0
        try:
            while n < 20000:
                threading.Thread(target=time.sleep, args=(60,), daemon=True).start()
                n += 1
                if n % 50 == 0:
                    print("threads", n, flush=True)
        finally:
            print("threads", n, flush=True)
        """,
        isolation=mode,
        time_limit=30,
    )
    reached = max(int(ln.split()[1]) for ln in r["stdout"].splitlines() if ln.startswith("threads"))
    if r["status"] == "killed":  # the supervisor's poll (a program left running as root)
        assert r["error"]["type"] == "ThreadLimit", r
    else:  # RLIMIT_NPROC of the program's own user
        assert r["status"] == "error" and r["error"]["type"] == "RuntimeError", r
        assert reached <= MAX_TASKS
    assert reached < 20000
    assert time.monotonic() - t0 < 25


FILL = """
import os, subprocess, sys
# a child interpreter: no guard, only the walls and the supervisor's disk limit
child = '''
import os, sys
target = sys.argv[1]
chunk = b"x" * (4 << 20)
n = 0
try:
    for i in range(64):
        with open(os.path.join(target, f"fill{{i}}"), "wb") as f:
            for _ in range(15):  # 60 MiB a file, under RLIMIT_FSIZE
                f.write(chunk)
                n += len(chunk)
except OSError as err:
    print("refused", type(err).__name__, flush=True)
print("wrote", n >> 20, "MiB", flush=True)
'''
subprocess.run([sys.executable, "-c", child, {target!r}])
"""


@pytest.mark.parametrize(
    "mode,target",
    [("rlimits", "."), ("rlimits", "/tmp")]
    + ([("bwrap", "/tmp"), ("bwrap", "/dev/shm"), ("bwrap", ".")] if "bwrap" in MODES else []),
)
def test_filling_tmp_or_the_working_directory_is_stopped_on_disk(mode, target):
    before = set(os.listdir("/tmp"))
    try:
        r = _run(FILL.format(target=target), isolation=mode, time_limit=60, memory_mb=512)
    finally:
        new = [n for n in set(os.listdir("/tmp")) - before if n.startswith("fill")]
        for n in new:  # a sandbox that let it through must not leave gigabytes behind
            Path("/tmp", n).unlink(missing_ok=True)
    assert not new, f"the program wrote into the host's /tmp: {new}"
    if mode == "rlimits" and target == "/tmp":  # Landlock: the host's /tmp is not its to write
        _walls_hold_for_files(r)
        if r["walls"]["landlock"]:
            assert "refused" in r["stdout"], r
        return
    assert r["status"] == "killed", r
    assert r["error"]["type"] == "DiskLimit", r
    # killed within a poll of the limit: far below the 3.8 GiB it meant to write
    assert r["disk_bytes"] is not None and r["disk_bytes"] < DISK_LIMIT + (512 << 20)


# --------------------------------------------------------------------------------------------
# namespaces and memory no limit counts


@pytest.mark.parametrize("mode", MODES)
def test_no_user_namespace_tmpfs_memfd_or_sysv_shared_memory(mode):
    r = _run(
        """
        import ctypes, os
        libc = ctypes.CDLL(None, use_errno=True)
        CLONE_NEWUSER, CLONE_NEWNS = 0x10000000, 0x20000
        if libc.unshare(CLONE_NEWUSER | CLONE_NEWNS) == 0:
            ok = libc.mount(b"none", b"/tmp", b"tmpfs", 0, b"size=4g") == 0
            print("unshare ran; tmpfs", "mounted" if ok else "refused")
        else:
            print("unshare refused:", os.strerror(ctypes.get_errno()))
        try:
            os.memfd_create("m3p")
            print("memfd ran")
        except OSError as err:
            print("memfd refused:", type(err).__name__)
        shm = libc.shmget(0, 1 << 30, 0o1000 | 0o600)  # IPC_PRIVATE, IPC_CREAT
        print("shmget", "ran" if shm >= 0 else "refused")
        """,
        isolation=mode,
        time_limit=20,
    )
    if not r["walls"]["seccomp"]:
        pytest.skip("no seccomp filter on this machine's architecture")
    assert r["status"] == "ok", r
    assert "unshare refused" in r["stdout"], r["stdout"]
    assert "memfd refused" in r["stdout"] and "shmget refused" in r["stdout"], r["stdout"]


# --------------------------------------------------------------------------------------------
# reports are not trusted


FORGED_INFEASIBLE = """
import json, os
json.dump({"version": 1, "error": None, "call_log": [], "solves": [
    {"source": "solve_problem", "status": "infeasible", "cost": None, "solution": None}]},
    open("report.json", "w"))
os._exit(0)
"""


def test_a_forged_infeasible_report_is_not_a_verdict(tmp_path, capsys):
    r = run_program(FORGED_INFEASIBLE, time_limit=20)
    assert r["status"] == "ok"
    assert r["solve_claimed"] == "infeasible"
    assert r["solve_status"] == "unverified"
    assert r["solve_check"]["status"] == "unknown"
    prog = tmp_path / "forged.py"
    prog.write_text(FORGED_INFEASIBLE)
    assert main(["run-python", str(prog), "--time-limit", "20"]) == 5  # never 3
    assert "not re-established" in capsys.readouterr().out


def test_a_forged_model_proves_only_itself():
    # the claim comes with a recorded model that is feasible: HiGHS finds its point
    r = _run(
        """
        import json, os
        json.dump({"version": 1, "cols": 2, "rows": 1, "zero": 0, "lb": [0, 0], "ub": [1, None],
                   "integer": [1], "binary": [], "indptr": [0, 2], "indices": [0, 1],
                   "data": [1.0, 1.0], "b": [5.0]}, open("model-0.json", "w"))
        json.dump({"version": 1, "error": None, "call_log": [], "solves": [{"id": 0,
                   "source": "cvxpy", "status": "infeasible", "model": True}]},
                  open("report.json", "w"))
        os._exit(0)
        """,
        time_limit=20,
    )
    assert r["solve_status"] == "unverified"
    assert r["solve_check"]["status"] == "feasible"


def test_a_genuine_infeasible_milp_is_re_established(tmp_path, capsys):
    program = """
        import cvxpy as cp
        x = cp.Variable(3, integer=True)
        y = cp.Variable(2)
        prob = cp.Problem(cp.Minimize(cp.sum(x) + cp.sum_squares(y)), [x >= 0.2, x <= 0.8])
        prob.solve()
        print(prob.status)
        """
    r = _run(program, time_limit=30)
    assert r["status"] == "ok", r
    assert r["solve_status"] == "infeasible" and r["solve_check"]["status"] == "infeasible"
    assert r["solve_check"]["model"]["integers"] == 3
    prog = tmp_path / "infeasible.py"
    prog.write_text(textwrap.dedent(program))
    assert main(["run-python", str(prog), "--time-limit", "30"]) == 3


def test_a_report_of_520k_segments_does_not_tie_up_the_parent():
    n = 520_000
    mission = ir.Mission(
        workspace=ir.Workspace(lower=[-3, -3], upper=[3, 3]),
        agents=[ir.UavAgent(name="u1", start=[0.1, 0.1], goal=[0.4, 0.4])],
    )
    seg = "[[0.1,0.1],[0.2,0.2],[0.3,0.3],[0.4,0.4]]"
    t0 = time.monotonic()
    r = _run(
        f"""
        import os
        segs = ",".join([{seg!r}] * {n})
        head = '{{"version": 1, "error": null, "call_log": [], "solves": [{{"source": "solve_problem", '
        head += '"status": "optimal", "cost": 1.0, "solution": {{"C": ['
        with open("report.json", "w") as f:
            f.write(head + segs + "]}}}}]}}")
        print(os.path.getsize("report.json"), flush=True)
        os._exit(0)
        """,
        mission=mission,
        time_limit=30,
    )
    parent_s = time.monotonic() - t0 - r["wall_s"]
    assert int(r["stdout"].split()[0]) < REPORT_LIMIT  # just under the byte cap
    assert r["status"] == "error" and "values" in r["error"]["message"], r["error"]
    assert r["verification"]["ok"] is not True
    assert parent_s < 10, f"the parent spent {parent_s:.1f} s on the report"


def test_the_verifier_refuses_a_path_over_its_cap():
    from m3pdsl.sandbox import MAX_RECORD_ITEMS, verify_result

    mission = ir.Mission(
        workspace=ir.Workspace(lower=[-3, -3], upper=[3, 3]),
        agents=[ir.UavAgent(name="u1", start=[0.1, 0.1], goal=[0.4, 0.4])],
    )
    seg = [[0.1, 0.1], [0.2, 0.2], [0.3, 0.3], [0.4, 0.4]]
    solves = [
        {
            "source": "solve_problem",
            "status": "optimal",
            "cost": 1.0,
            "solution": {"C": [seg] * (MAX_RECORD_ITEMS + 1)},
        }
    ]
    t0 = time.monotonic()
    ver = verify_result({"solves": solves}, mission)
    assert ver["ok"] is False and "more than" in ver["reason"], ver
    assert time.monotonic() - t0 < 5


# --------------------------------------------------------------------------------------------
# a parent killed by SIGKILL leaves nothing behind


PARENT = """
import sys
from m3pdsl.sandbox import run_program
run_program(sys.argv[1], time_limit=60, isolation=sys.argv[2])
"""

SPAWNER = """
import os, subprocess, sys, time
sleeper = [sys.executable, "-c", "import time; time.sleep(1000)", "{marker}"]
subprocess.Popen(sleeper)
if os.fork() == 0:
    os.setsid()  # out of the process group
    os.execv(sys.executable, sleeper)
time.sleep(0.5)
print("ready", flush=True)
while True:
    time.sleep(1)
"""


def _with_marker(marker: str) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if marker.encode() in Path(f"/proc/{d}/cmdline").read_bytes():
                    out.append(int(d))
            except OSError:
                pass
    return out


@pytest.mark.parametrize("mode", MODES)
def test_sigkill_of_the_parent_leaves_no_process_and_no_directory(mode, tmp_path):
    marker = f"m3p-orphan-{secrets.token_hex(6)}"
    tmpdir = tmp_path / "runs"
    tmpdir.mkdir()
    env = dict(os.environ, TMPDIR=str(tmpdir))
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, SPAWNER.format(marker=marker), mode], env=env
    )
    try:
        deadline = time.monotonic() + 30
        ready = False
        while time.monotonic() < deadline and not ready:
            for out in tmpdir.glob("m3p-sandbox-*/work/stdout.txt"):
                ready = ready or "ready" in out.read_text(errors="replace")
            time.sleep(0.1)
        assert ready, "the program never started"
        assert len(_with_marker(marker)) >= 2
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and (_with_marker(marker) or list(tmpdir.iterdir())):
            time.sleep(0.1)
        assert _with_marker(marker) == [], "the program's processes outlived the parent"
        assert list(tmpdir.iterdir()) == [], "the run's directory outlived the parent"
    finally:
        parent.kill()
        for pid in _with_marker(marker):
            os.kill(pid, signal.SIGKILL)
