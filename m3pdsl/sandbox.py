"""Run an untrusted Python program in the paper's format in a separate, limited process.

A language model trained in the paper's style writes a Python program that calls the handbook's
functions (`m3pdsl.handbook`, the 23 discretization functions plus `solve_problem`) and CVXPY.
`run_program` runs such a program and returns what it did as plain data; given the mission the
program was written for, it also checks the program's plan against the mission (`m3pdsl.verify`).

Three processes take part:

- the *parent* (`run_program`) makes a fresh temporary working directory, starts the supervisor
  in a new session (`start_new_session=True`), reads back and validates what comes out, kills
  the supervisor's process group in any case (`os.killpg`), and deletes the directory;
- the *supervisor* (trusted code: `python -m m3pdsl.sandbox supervise`, inside bubblewrap when
  that works here) marks itself a child subreaper (`PR_SET_CHILD_SUBREAPER`), so that every
  process the program starts stays its descendant even when orphaned; it starts the runner with
  rlimits, enforces the wall-clock limit, and when the runner ends or runs out of time it kills
  every descendant it has, so nothing the program started outlives it;
- the *runner* (`python -m m3pdsl.sandbox run`) installs a guard (an audit hook), makes the
  handbook's names, `np` and `cp` available where the program uses them (the paper's programs
  call the API without importing it), records every `solve_problem` call and every
  `cvxpy.Problem.solve`, executes the program, and writes a JSON report into the working
  directory: the error (type, message, the program's line), the solves, and the handbook
  session's run log (the name of every handbook call, the paper's `run_log.txt`).

Limits on the runner (`resource.setrlimit`): RLIMIT_AS (memory), RLIMIT_CPU (time limit + 1 s
of CPU), RLIMIT_FSIZE (64 MiB per file), RLIMIT_NOFILE (1024), RLIMIT_CORE (0), RLIMIT_NPROC
(the user's current tasks + 256; not set for root, whom the kernel exempts from it). The
supervisor also kills everything when the program has more than 64 live processes (a fork
bomb, caught by polling /proc every 0.1 s: best effort), and the runner's guard refuses to
start more than 256 processes in all (`MAX_SPAWNS`: every `os.fork`, `subprocess` and
`posix_spawn` of the runner and of the processes it forked, counted in memory they share), so
a Python fork bomb (`while True: os.fork()`) stops there even for root, whom no RLIMIT_NPROC
holds, long before it could take the machine's process ids; a program started by exec (a shell
fork bomb) is not counted.

What holds in each mode (`result["isolation"]`):

- `"bwrap"` (bubblewrap installed and working: probed once per process): the sandbox sees the
  file system read-only except its working directory, a fresh `/tmp` and `/dev` (both discarded
  with the sandbox), has its own network namespace with nothing but a loopback of its own (no
  route out and no host service reachable, native code and child processes included), its own
  PID namespace (it cannot see or signal processes outside, and the kernel kills all of it when
  the supervisor goes), IPC and UTS namespaces, no capabilities (bubblewrap drops them), and
  dies with the parent. Not limited: CPU share, the number of processes for root (the 64-process
  poll above), the size of the working directory beyond RLIMIT_FSIZE per file.
- `"rlimits"` (no working bubblewrap): the same process limits and the same cleanup of
  descendants, but no file system or PID isolation. The runner's guard refuses *Python-level*
  writes outside the working directory (open for writing, rename, remove, mkdir, chmod, ...:
  `PermissionError`) and Python-level network sockets (anything but AF_UNIX) and name lookups.
  These are guards against accidents, not walls: native code (ctypes, a C extension) and child
  processes are not guarded, and a program running as the same user can signal or ptrace other
  processes of that user, the supervisor included. When the supervisor may unshare a network
  namespace (root with CAP_SYS_ADMIN) it does so for the runner, and `result["network"]` is
  `"namespace"`; otherwise it is `"guard"` and only the Python-level block holds.

The guard is installed in both modes, so a program sees the same refusals in either: besides
the writes and sockets above, shell command lines (`os.system`, `os.popen`, `subprocess` with
`shell=True`: in rlimits mode a shell would run unconfined, as the user) and more than
`MAX_SPAWNS` processes. Only the runner writes the report (a forked child that ends, or fails,
exits without it).
Environment: cwd, HOME and TMPDIR are the working directory; the environment is otherwise
rebuilt from scratch (PATH, a PYTHONPATH that finds this package, one thread per BLAS).

The report is written by code running in the program's own process, so a hostile program could
forge it; the parent therefore validates its shape and sizes, and the verdict comes from the
verifier, which checks the plan against the mission's geometry, not the program's claims.

What the verifier is given (`result["verification"]["mapped"]` says where each agent's plan
came from): the solutions of the program's `solve_problem` calls, in call order and key order,
with nested dicts (one var_dict per robot) read as dotted paths. The handbook's var_dicts are
recognized by their keys: `pivots` + `sectors` is a chain (its facets are `sectors`' columns),
with `contacts` too a gripper; `contacts` alone a contact selection; `positions` + `active` a
biped (the active steps); any other array of shape `(N, 4, d)` (d the workspace's dimension), or
under a key named `C...` of the handbook's shape `(4 N, d)` (row `4 j + k` is control point k of
segment j; a list of them for several UAVs), a UAV's Bezier control points (the same values
under a second key, the handbook's `C` list beside `C_0`, `C_1`, count once). A record whose
path names an agent (`drone`, `drone.C`, `C_drone`) goes to that agent; the others go to the
remaining agents of that modality in the mission's order, and only when their counts are equal
(otherwise those agents are left unmapped and the result says why). A selection's held contact
is taken to be the one nearest the tip of the chain that holds it. A biped's step length is the
mission's and its lateral direction that of its solved starting feet. A free shared point is
the solution entry named after it (or `shared_points_<i>` for the i-th free point, the LLM's own
convention), else the solved quantity of the first mapped agent coupled to it. The plan is then
checked by `m3pdsl.verify.verify_mission`, the same verifier as `m3p solve`'s.
"""

from __future__ import annotations

import ast
import contextlib
import json
import math
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from m3pdsl.ir import models as ir

# The paper's LLM-callable API (appendix "LLM-Callable API"): 23 functions plus `solve_problem`.
PAPER_API: tuple[str, ...] = (
    "generate_iris_regions",
    "augment_iris_regions",
    "initialize_trajectory_problem",
    "initialize_kinematic_problem",
    "initialize_footstep_problem",
    "initialize_finger_selection_problem",
    "initialize_grasp_problem",
    "build_finger_select_object",
    "sample_finger_contact_candidates",
    "build_grasp_object",
    "add_segment_assignment_constraints",
    "add_region_membership_constraints",
    "add_collision_free_constraints",
    "add_spatial_relation_constraints",
    "add_trajectory_continuity_constraints",
    "add_trajectory_endpoint_constraints",
    "add_reachability_constraints",
    "add_kinematic_constraints",
    "add_base_target_constraints",
    "add_contact_selection_constraints",
    "add_end_effector_constraints",
    "add_wrench_constraints",
    "add_objective",
    "solve_problem",
)

STATUSES = ("ok", "error", "timeout", "memory", "killed")

PROGRAM_FILE = "program.py"
REPORT_FILE = "report.json"
STDOUT_FILE = "stdout.txt"
STDERR_FILE = "stderr.txt"
CONFIG_FILE = "sandbox.json"

OUTPUT_LIMIT = 64 * 1024  # bytes of each of stdout and stderr kept (head and tail)
REPORT_LIMIT = 32 * 1024 * 1024  # bytes of the runner's report the parent reads at most
SOLUTION_ELEMENTS = 1_000_000  # numbers the runner keeps across all solutions
CALL_LOG_LIMIT = 10_000  # entries of the call log kept
FILE_SIZE_LIMIT = 64 * 1024 * 1024
OPEN_FILES_LIMIT = 1024
MAX_PROCESSES = 64
MAX_SPAWNS = 4 * MAX_PROCESSES  # processes the program may start in all (the guard's count)
STARTUP_GRACE_S = 20.0  # the parent's margin over the time limit before it kills the supervisor

_PR_SET_CHILD_SUBREAPER = 36
_CLONE_NEWNET = 0x40000000


# --------------------------------------------------------------------------------------------
# the parent


def run_program(
    path_or_source: str | os.PathLike,
    mission: ir.Mission | None = None,
    time_limit: float = 60,
    memory_mb: int = 2048,
    isolation: str = "auto",
) -> dict[str, Any]:
    """Run a Python program (a file, or its source text) in the sandbox; the result as a dict.

    `isolation` is `"auto"` (bubblewrap when it works here, else rlimits), `"bwrap"` (an error
    when it does not work) or `"rlimits"`. With `mission`, the program's plan is verified
    against it (`result["verification"]`). Keys of the result: status (`ok`, `error`,
    `timeout`, `memory`, `killed`), exit_code, solve_status and objective and solution (of the
    last `solve_problem` call, else of the last `cvxpy.Problem.solve`), solves (every call, in
    order), call_log, stdout, stderr, error (`{type, message, line}` or None), wall_s,
    isolation, network, leftover_processes (killed after the program ended), max_rss_mb.
    """
    if time_limit <= 0:
        raise ValueError(f"time_limit must be positive, got {time_limit}")
    if memory_mb < 64:
        raise ValueError(f"memory_mb must be at least 64, got {memory_mb}")
    source = _program_source(path_or_source)
    mode = _isolation_mode(isolation)
    workdir = Path(tempfile.mkdtemp(prefix="m3p-sandbox-")).resolve()
    try:
        (workdir / PROGRAM_FILE).write_text(source, encoding="utf-8")
        config = {
            "workdir": str(workdir),
            "time_limit": float(time_limit),
            "memory_mb": int(memory_mb),
            "netns": mode == "rlimits",
            "max_processes": MAX_PROCESSES,
            "max_spawns": MAX_SPAWNS,
        }
        (workdir / CONFIG_FILE).write_text(json.dumps(config))
        cmd = [
            sys.executable,
            "-s",
            "-B",
            "-m",
            "m3pdsl.sandbox",
            "supervise",
            str(workdir / CONFIG_FILE),
        ]
        if mode == "bwrap":
            cmd = _bwrap_prefix(workdir) + cmd
        t0 = time.monotonic()
        sup_out, sup_err, sup_rc = _run_supervisor(cmd, workdir, time_limit + STARTUP_GRACE_S)
        wall = time.monotonic() - t0
        result = _collect(workdir, sup_out, sup_err, sup_rc, mode)
        result["wall_s"] = round(result.get("wall_s") or wall, 3)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    if mission is not None:
        result["verification"] = verify_result(result, mission)
    return result


def format_result(result: dict, name: str = "program") -> str:
    """A short report of a run: status, the last solve, the error, the verification."""
    obj = result["objective"]
    lines = [
        f"{name}: {result['status']}"
        + (f", solve {result['solve_status']}" if result["solve_status"] else "")
        + (f", objective {obj:.6g}" if obj is not None else "")
        + f" ({result['wall_s']:.2f} s, isolation {result['isolation']})"
    ]
    if result["error"]:
        e = result["error"]
        where = f" at line {e['line']}" if e["line"] else ""
        lines.append(f"  {e['type']}{where}: {e['message']}")
    if result["call_log"]:
        lines.append(f"  handbook calls: {len(result['call_log'])}")
    if result["leftover_processes"]:
        lines.append(f"  killed {result['leftover_processes']} process(es) it left running")
    ver = result.get("verification")
    if ver is not None:
        if ver["ok"]:
            lines.append("  verified: all checks passed")
        for c in (ver.get("verdict") or {}).get("checks", []):
            if not c["ok"]:
                agent = f" [{c['agent']}]" if c["agent"] else ""
                lines.append(f"  FAIL {c['name']}{agent}: {c['detail']}")
        if ver["reason"]:
            lines.append(f"  not verified: {ver['reason']}")
    return "\n".join(lines)


def _program_source(path_or_source: str | os.PathLike) -> str:
    if isinstance(path_or_source, os.PathLike) or (
        isinstance(path_or_source, str)
        and "\n" not in path_or_source
        and path_or_source.endswith(".py")
    ):
        return Path(path_or_source).read_text(encoding="utf-8")
    if not isinstance(path_or_source, str):
        raise TypeError(f"expected a path or source text, got {type(path_or_source).__name__}")
    return path_or_source


def _package_root() -> str:
    return str(Path(__file__).resolve().parent.parent)


def _child_env(workdir: Path) -> dict[str, str]:
    wd = str(workdir)
    return {
        "PATH": os.environ.get("PATH", "/usr/local/bin:/usr/bin:/bin"),
        "HOME": wd,
        "TMPDIR": wd,
        "TMP": wd,
        "TEMP": wd,
        "PYTHONPATH": _package_root(),
        "PYTHONDONTWRITEBYTECODE": "1",
        "PYTHONNOUSERSITE": "1",
        "PYTHONHASHSEED": "0",
        "PYTHONIOENCODING": "utf-8",
        "LANG": "C.UTF-8",
        "MPLBACKEND": "Agg",
        "MPLCONFIGDIR": os.path.join(wd, ".matplotlib"),
        "XDG_CACHE_HOME": os.path.join(wd, ".cache"),
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "M3P_SANDBOX": "1",
    }


def _hidden_by_tmpfs() -> list[str]:
    """What the child needs that lives under /tmp or /var/tmp (a virtual environment or a clone
    there, as in CI): the fresh tmpfs would hide it, so it is bound back read-only."""
    import m3pdsl

    need = {sys.prefix, sys.base_prefix, str(Path(sys.executable).resolve().parent)}
    need.add(str(Path(m3pdsl.__file__).resolve().parents[1]))
    out: list[str] = []
    for p in sorted(need):
        if p.startswith(("/tmp/", "/var/tmp/")) and Path(p).exists():
            out += ["--ro-bind", p, p]
    return out


def _bwrap_prefix(workdir: Path) -> list[str]:
    wd = str(workdir)
    return [
        "bwrap",
        "--unshare-net",
        "--unshare-pid",
        "--unshare-ipc",
        "--unshare-uts",
        "--unshare-cgroup-try",
        "--die-with-parent",
        "--new-session",
        "--ro-bind",
        "/",
        "/",
        "--dev",
        "/dev",
        "--proc",
        "/proc",
        "--tmpfs",
        "/tmp",
        "--tmpfs",
        "/var/tmp",
        *_hidden_by_tmpfs(),
        "--bind",
        wd,
        wd,
        "--chdir",
        wd,
        "--",
    ]


@cache
def bwrap_available() -> bool:
    """Whether bubblewrap is installed and can make the namespaces the sandbox needs, here."""
    exe = shutil.which("bwrap")
    if exe is None:
        return False
    probe = [
        exe,
        "--unshare-net",
        "--unshare-pid",
        "--die-with-parent",
        "--ro-bind",
        "/",
        "/",
        "--dev",
        "/dev",
        "--proc",
        "/proc",
        "--tmpfs",
        "/tmp",
        "--",
        "true",
    ]
    try:
        done = subprocess.run(probe, capture_output=True, timeout=10, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def _isolation_mode(isolation: str) -> str:
    if isolation == "rlimits":
        return "rlimits"
    if isolation == "bwrap":
        if not bwrap_available():
            raise RuntimeError(
                "bubblewrap is not installed or cannot create namespaces here "
                "(install the Debian package `bubblewrap`, or use isolation='rlimits')"
            )
        return "bwrap"
    if isolation != "auto":
        raise ValueError(f"isolation must be 'auto', 'bwrap' or 'rlimits', got {isolation!r}")
    return "bwrap" if bwrap_available() else "rlimits"


def _run_supervisor(cmd: list[str], workdir: Path, timeout: float) -> tuple[bytes, bytes, int]:
    proc = subprocess.Popen(
        cmd,
        cwd=workdir,
        env=_child_env(workdir),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _killpg(proc.pid)
        out, err = proc.communicate()
        err += b"\nm3p sandbox: the supervisor did not finish in time and was killed\n"
    finally:
        _killpg(proc.pid)
    return out, err, proc.returncode


def _killpg(pgid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGKILL)


def _open_regular(path: Path):
    """A file the sandbox wrote, opened for reading: never through a symlink it may have put
    there, and only a regular file (else OSError)."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OSError(f"{path.name} is not a regular file")
    return os.fdopen(fd, "rb")


def _read_capped(path: Path, limit: int = OUTPUT_LIMIT) -> str:
    try:
        with _open_regular(path) as f:
            size = os.fstat(f.fileno()).st_size
            if size <= limit:
                data = f.read()
            else:
                head = f.read(limit // 2)
                f.seek(size - limit // 2)
                tail = f.read()
                cut = size - len(head) - len(tail)
                data = head + f"\n[... {cut} bytes cut ...]\n".encode() + tail
    except OSError:
        return ""
    return data.decode("utf-8", errors="replace")


def _collect(workdir: Path, sup_out: bytes, sup_err: bytes, sup_rc: int, mode: str) -> dict:
    """The result from the supervisor's and the runner's reports, each validated."""
    result: dict[str, Any] = {
        "status": "error",
        "exit_code": None,
        "solve_status": None,
        "objective": None,
        "solution": None,
        "solves": [],
        "call_log": [],
        "stdout": _read_capped(workdir / STDOUT_FILE),
        "stderr": _read_capped(workdir / STDERR_FILE),
        "error": None,
        "wall_s": None,
        "isolation": mode,
        "network": "namespace" if mode == "bwrap" else "guard",
        "leftover_processes": 0,
        "max_rss_mb": None,
    }
    sup = _supervisor_report(sup_out)
    if sup is None:
        text = sup_err.decode("utf-8", errors="replace").strip()[-2000:]
        result["status"] = "killed" if sup_rc is not None and sup_rc < 0 else "error"
        result["error"] = {
            "type": "SandboxError",
            "message": f"the sandbox's supervisor failed (exit {sup_rc}): {text}",
            "line": None,
        }
        return result
    result["wall_s"] = sup["wall_s"]
    result["leftover_processes"] = sup["killed"]
    result["max_rss_mb"] = sup["max_rss_mb"]
    if mode == "rlimits" and sup["netns"]:
        result["network"] = "namespace"
    rc = sup["returncode"]
    result["exit_code"] = rc

    report, problem = _runner_report(workdir / REPORT_FILE)
    if report is not None:
        result["solves"] = report["solves"]
        result["call_log"] = report["call_log"]
        last = _last_solve(report["solves"])
        if last is not None:
            result["solve_status"] = last["status"]
            result["objective"] = last["cost"]
            result["solution"] = last["solution"]
        result["error"] = report["error"]

    if sup["outcome"] == "timeout" or (rc is not None and rc == -signal.SIGXCPU):
        result["status"] = "timeout"
        result["error"] = {
            "type": "TimeLimit",
            "message": "the program ran past its time limit and was killed",
            "line": None,
        }
    elif sup["outcome"] == "processes":
        result["status"] = "killed"
        result["error"] = {
            "type": "ProcessLimit",
            "message": f"the program had more than {MAX_PROCESSES} live processes",
            "line": None,
        }
    elif report is not None and report["memory"]:
        result["status"] = "memory"
    elif report is not None:
        result["status"] = "ok" if report["error"] is None and rc == 0 else "error"
        if report["error"] is None and rc != 0:
            result["error"] = {
                "type": "ExitCode",
                "message": f"the program ended with exit code {rc}",
                "line": None,
            }
    elif rc is not None and rc < 0:
        name = signal.Signals(-rc).name if -rc in signal.valid_signals() else str(-rc)
        if _looks_out_of_memory(result["stderr"]):
            result["status"] = "memory"
            message = f"the program ran out of memory and was killed by {name}"
        else:
            result["status"] = "killed"
            message = f"the program was killed by {name}"
        result["error"] = {"type": "Signal", "message": message, "line": None}
    else:
        result["status"] = "error"
        result["error"] = {
            "type": "NoReport",
            "message": f"the program ended (exit code {rc}) without the runner's report: {problem}",
            "line": None,
        }
    return result


def _looks_out_of_memory(stderr: str) -> bool:
    tail = stderr[-4000:]
    return any(s in tail for s in ("MemoryError", "bad_alloc", "Cannot allocate memory"))


def _last_solve(solves: list[dict]) -> dict | None:
    handbook = [s for s in solves if s["source"] == "solve_problem"]
    if handbook:
        return handbook[-1]
    return solves[-1] if solves else None


def _supervisor_report(raw: bytes) -> dict | None:
    try:
        line = raw.decode("utf-8").strip().splitlines()[-1]
        obj = json.loads(line)
    except (UnicodeDecodeError, IndexError, ValueError):
        return None
    if not isinstance(obj, dict) or obj.get("outcome") not in ("exited", "timeout", "processes"):
        return None
    rc = obj.get("returncode")
    if rc is not None and not isinstance(rc, int):
        return None
    return {
        "outcome": obj["outcome"],
        "returncode": rc,
        "wall_s": _number(obj.get("wall_s")),
        "killed": obj["killed"] if isinstance(obj.get("killed"), int) else 0,
        "max_rss_mb": _number(obj.get("max_rss_mb")),
        "netns": obj.get("netns") is True,
    }


def _number(x) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    return float(x) if math.isfinite(x) else None


def _runner_report(path: Path) -> tuple[dict | None, str]:
    """The runner's report, validated; (None, why) when it is missing or malformed."""
    try:
        with _open_regular(path) as f:
            raw = f.read(REPORT_LIMIT + 1)
    except FileNotFoundError:
        return None, "there is no report (the program exited early or was killed)"
    except OSError as err:
        return None, f"the report cannot be read ({err})"
    if len(raw) > REPORT_LIMIT:
        return None, f"the report is more than the {REPORT_LIMIT} bytes read"
    try:
        obj = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        return None, f"the report is not JSON ({err})"
    try:
        return _validate_report(obj), ""
    except (TypeError, ValueError, RecursionError) as err:
        return None, f"the report is malformed: {err}"


def _expect(cond: bool, what: str) -> None:
    if not cond:
        raise ValueError(what)


def _validate_report(obj) -> dict:
    _expect(isinstance(obj, dict) and obj.get("version") == 1, "not a version 1 report object")
    err = obj.get("error")
    if err is not None:
        _expect(isinstance(err, dict), "`error` is not an object")
        _expect(isinstance(err.get("type"), str), "`error.type` is not a string")
        _expect(isinstance(err.get("message"), str), "`error.message` is not a string")
        line = err.get("line")
        _expect(line is None or (isinstance(line, int) and not isinstance(line, bool)), "line")
        err = {"type": err["type"][:200], "message": err["message"][:4000], "line": line}
    solves = obj.get("solves")
    _expect(isinstance(solves, list), "`solves` is not a list")
    clean = []
    for s in solves:
        _expect(isinstance(s, dict), "a solve is not an object")
        _expect(s.get("source") in ("solve_problem", "cvxpy"), "a solve has an unknown source")
        status = s.get("status")
        _expect(status is None or isinstance(status, str), "a solve's status is not a string")
        sol = s.get("solution")
        _expect(sol is None or isinstance(sol, dict), "a solution is not an object")
        if sol is not None:
            sol = {str(k)[:200]: _validate_value(v, 0) for k, v in sol.items()}
        clean.append(
            {
                "source": s["source"],
                "status": status[:100] if status is not None else None,
                "cost": _number(s.get("cost")),
                "solution": sol,
            }
        )
    log = obj.get("call_log")
    _expect(isinstance(log, list), "`call_log` is not a list")
    _expect(all(isinstance(e, str) for e in log), "a call-log entry is not a string")
    log = [e[:200] for e in log[:CALL_LOG_LIMIT]]
    return {"error": err, "solves": clean, "call_log": log, "memory": obj.get("memory") is True}


def _validate_value(v, depth: int):
    _expect(depth <= 8, "a solution value is nested more than 8 deep")
    if v is None or isinstance(v, bool | str):
        return v if not isinstance(v, str) else v[:1000]
    if isinstance(v, int | float):
        return _number(v)
    if isinstance(v, list):
        return [_validate_value(x, depth + 1) for x in v]
    if isinstance(v, dict):
        return {str(k)[:200]: _validate_value(x, depth + 1) for k, x in v.items()}
    raise ValueError(f"a solution value of type {type(v).__name__}")


# --------------------------------------------------------------------------------------------
# verification: the program's solution mapped back to the mission


def verify_result(result: dict, mission: ir.Mission) -> dict:
    """Map a run's solutions to `mission`'s agents and free points and verify the plan against
    the mission (`m3pdsl.verify.verify_mission`; what is mapped: the module docstring).

    `ok` is True only when every agent was mapped and every check passed, False when a check
    failed or an agent could not be mapped, None when there was nothing to verify.
    """
    from m3pdsl.verify import verify_mission

    plan, out = result_plan(result, mission)
    if plan is None:
        return out
    verdict = verify_mission(mission, plan)
    out["verdict"] = verdict.to_json()
    out["ok"] = verdict.ok and not out["unmapped"]
    if out["unmapped"]:
        out["reason"] = "not mapped: " + "; ".join(f"{k}: {v}" for k, v in out["unmapped"].items())
    return out


def result_plan(result: dict, mission: ir.Mission):
    """The plan a run's solutions give `mission`'s agents and free points (what
    :func:`verify_result` verifies), and the mapping's report (`mapped`, `unmapped`, `reason`);
    the plan is None when the run has no solution."""
    import numpy as np

    from m3pdsl.verify import Plan

    out: dict[str, Any] = {"ok": None, "mapped": {}, "unmapped": {}, "reason": None}
    solves = [s for s in result.get("solves", []) if s["source"] == "solve_problem"]
    if not solves:
        solves = result.get("solves", [])
    if not any(s["solution"] for s in solves):
        out["reason"] = "the program produced no solution to verify"
        return None, out
    records = _records(solves, mission.workspace.dim, np)
    plan = Plan()
    for modality, kinds in _RECORD_KINDS.items():
        agents = [a for a in mission.agents if a.modality == modality]
        if agents:
            _assign(mission, agents, kinds, records, plan, out, np)
    plan.points = _solved_points(mission, solves, plan, out["mapped"], np)
    return plan, out


# What a mission modality's solution looks like among the handbook's var_dicts.
_RECORD_KINDS = {
    "uav": ("uav",),
    "arm": ("chain",),
    "biped": ("biped",),
    "fingers": ("hand",),
    "gripper": ("gripper",),
}


def _flat_items(d: dict, prefix: str = ""):
    """(dotted key, value) of a nested solution dict, in order."""
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flat_items(v, key + ".")
        else:
            yield key, v


def _dicts(d: dict, prefix: str = ""):
    """Every dict in a nested solution with its dotted path ('' for the top)."""
    yield prefix.rstrip("."), d
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _dicts(v, f"{prefix}{k}.")


def _array(v, np, ndim: int | None = None):
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return None
    if a.dtype == object or (ndim is not None and a.ndim != ndim) or not np.all(np.isfinite(a)):
        return None
    return a


def _records(solves: list[dict], dim: int, np) -> list[dict]:
    """The robots' solved variables found in the solutions, in call and key order: UAV control
    points, chains (pivots + sectors), bipeds (positions + active), contact selections
    (contacts), grippers (a chain and its contacts in one var_dict)."""
    out: list[dict] = []
    for k, s in enumerate(solves, 1):
        seen: list = []
        for path, d in _dicts(s["solution"] or {}):
            where = f"solve {k}" + (f": {path}" if path else "")
            chain = _array(d.get("pivots"), np, 2) if "pivots" in d else None
            sectors = _array(d.get("sectors"), np, 2) if "sectors" in d else None
            contacts = _array(d.get("contacts"), np, 2) if "contacts" in d else None
            if chain is not None and chain.shape[1] == 2 and sectors is not None:
                rec = {"pivots": chain, "facets": sectors.shape[1]}
                if contacts is not None:
                    out.append({"kind": "gripper", "hint": path, "where": where, **rec})
                    out[-1]["contacts"] = contacts
                else:
                    out.append({"kind": "chain", "hint": path, "where": where, **rec})
                continue
            if contacts is not None and contacts.shape[-1:] == (2,):
                out.append({"kind": "hand", "hint": path, "where": where, "contacts": contacts})
                continue
            pos, active = d.get("positions"), d.get("active")
            if pos is not None and active is not None:
                p, a = _array(pos, np, 2), _array(active, np, 1)
                if p is not None and a is not None and len(p) == len(a):
                    steps = p[a > 0.5]
                    out.append({"kind": "biped", "hint": path, "where": where, "steps": steps})
                    continue
            for key, value in d.items():
                if isinstance(value, dict):
                    continue
                arrays = _control_point_arrays(value, dim, str(key).startswith("C"), np)
                for j, arr in enumerate(arrays):
                    if any(arr.shape == x.shape and np.array_equal(arr, x) for x in seen):
                        continue  # the same variable under a second key (the handbook's C list)
                    seen.append(arr)
                    at = f"{where}{'.' if path else ': '}{key}" + (
                        f"[{j}]" if len(arrays) > 1 else ""
                    )
                    hint = f"{path}.{key}" if path else str(key)
                    out.append({"kind": "uav", "hint": hint, "where": at, "control": arr})
    return out


def _named(agent: str, hint: str) -> bool:
    parts = hint.split(".")
    return agent in parts or parts[-1] == f"C_{agent}"


def _assign(mission, agents, kinds, records, plan, out, np) -> None:
    """Give each agent of one modality its record: by name where a key names it, the rest in
    order, and nothing when the counts of the rest differ."""
    mine = [r for r in records if r["kind"] in kinds and not r.get("used")]
    chosen: dict[str, dict] = {}
    for a in agents:
        r = next((r for r in mine if _named(a.name, r["hint"]) and not r.get("used")), None)
        if r is not None:
            r["used"] = True
            chosen[a.name] = r
    rest = [a for a in agents if a.name not in chosen]
    free = [r for r in mine if not r.get("used")]
    if rest and len(free) != len(rest):
        why = (
            f"found {len(free)} unnamed {kinds[0]} solution(s) for {len(rest)} "
            f"{agents[0].modality}(s) ({', '.join(a.name for a in rest)}): cannot tell which "
            "belongs to which"
        )
        for a in rest:
            out["unmapped"][a.name] = why
        rest = []
    for a, r in zip(rest, free, strict=False):
        r["used"] = True
        chosen[a.name] = r
    for a in agents:
        r = chosen.get(a.name)
        if r is None:
            continue
        why = _add_to_plan(mission, a, r, plan, np)
        if why:
            out["unmapped"][a.name] = why
        else:
            out["mapped"][a.name] = f"{_WHAT[r['kind']]} from {r['where']}"


_WHAT = {
    "uav": "Bezier control points",
    "chain": "chain pivots",
    "gripper": "chain pivots and contacts",
    "biped": "active footsteps",
    "hand": "contacts",
}


def _holds(mission, agent) -> str | None:
    """The object a chain's tip holds: a gripper its own, an arm a coupled contact's."""
    from m3pdsl.ir import models as irm

    if isinstance(agent, irm.GripperAgent):
        return agent.object
    target = _coupled(mission, f"{agent.name}.target")
    for b in mission.agents:
        if isinstance(b, irm.FingersAgent) and f"{b.name}.contact" in target:
            return b.object
    return None


def _coupled(mission, node: str) -> set[str]:
    """The point quantities and shared points equal to `node` (the compiler's classes)."""
    from m3pdsl.compiler.lower import _couplings

    classes, _ = _couplings(mission)
    root = classes.find(node)
    return set(classes.groups().get(root, [node]))


def _add_to_plan(mission, a, r, plan, np) -> str | None:
    from m3pdsl.primitives.footstep import (
        DEFAULT_STEP_LENGTH,
        default_min_separation,
        default_stance_width,
    )
    from m3pdsl.verify.mission import ArmPlan, GraspPlan, WalkPlan

    kind = r["kind"]
    if kind == "uav":
        plan.paths[a.name] = r["control"]
        return None
    if kind in ("chain", "gripper"):
        if r["pivots"].shape != (len(a.links) + 1, 2):
            return f"pivots of shape {r['pivots'].shape}, expected ({len(a.links) + 1}, 2)"
        plan.arms[a.name] = ArmPlan(r["pivots"], int(r["facets"]), _holds(mission, a))
        if kind == "chain":
            return None
    if kind in ("hand", "gripper"):
        contacts = r["contacts"].reshape(-1, 2)
        tip = _tip_holding(mission, a, plan)
        if tip is not None:  # the held contact (at a tip) goes first
            first = int(np.argmin(np.linalg.norm(contacts - tip, axis=1)))
            contacts = contacts[[first] + [j for j in range(len(contacts)) if j != first]]
        plan.grasps[a.name] = GraspPlan(contacts)
        return None
    step = a.step_length or DEFAULT_STEP_LENGTH
    steps = r["steps"]
    if len(steps) < 2:
        return "fewer than two active footsteps"
    e = steps[0] - steps[1]
    if np.linalg.norm(e) < 1e-9:
        return "the starting feet coincide"
    plan.walks[a.name] = WalkPlan(
        steps,
        step,
        e / np.linalg.norm(e),
        default_min_separation(step),
        default_stance_width(step),
    )
    return None


def _tip_holding(mission, a, plan):
    """The tip of the chain that holds contact `a.contact` (its own chain for a gripper)."""
    if a.name in plan.arms and a.modality == "gripper":
        return plan.arms[a.name].pivots[-1]
    group = _coupled(mission, f"{a.name}.contact")
    for name, arm in plan.arms.items():
        if f"{name}.target" in group:
            return arm.pivots[-1]
    return None


def _control_point_arrays(value, dim: int, stacked: bool, np) -> list:
    """The (N, 4, dim) control-point arrays in one solution value: itself, a stack of them, a
    list of them; with `stacked` (a key named C...) also the handbook's (4 N, dim) layout, row
    4 j + k control point k of segment j."""
    if not isinstance(value, list) or not value:
        return []
    arr = _array(value, np)
    if arr is not None:
        if arr.ndim == 3 and arr.shape[1] == 4 and arr.shape[2] == dim:
            return [arr]
        if arr.ndim == 4 and arr.shape[2] == 4 and arr.shape[3] == dim:
            return list(arr)
        if stacked and arr.ndim == 2 and arr.shape[1] == dim and arr.shape[0] % 4 == 0:
            return [arr.reshape(-1, 4, dim)]
        if stacked and arr.ndim == 3 and arr.shape[2] == dim and arr.shape[1] % 4 == 0:
            return [x.reshape(-1, 4, dim) for x in arr]
        return []
    out = []
    for v in value:
        got = _control_point_arrays(v, dim, stacked, np)
        if len(got) != 1:
            return []
        out.append(got[0])
    return out


def _solved_points(mission, solves, plan, mapped, np) -> dict:
    """Free shared points: a solution entry named after the point (or `shared_points_<i>`),
    else the solved quantity of the first mapped agent that the point is coupled to."""
    dim = mission.workspace.dim
    values: dict[str, Any] = {}
    for s in solves:
        for key, v in _flat_items(s["solution"] or {}):
            values.setdefault(key.split(".")[-1], v)
    quantities = plan.quantities()
    for name, c in plan.paths.items():
        quantities[f"{name}.start"], quantities[f"{name}.goal"] = c[0, 0], c[-1, 3]
    points = {}
    free = [p for p in mission.points if p.position is None]
    for i, p in enumerate(free):
        for key in (p.name, f"shared_points_{i}"):
            arr = _array(values.get(key), np, 1)
            if arr is not None and arr.shape == (dim,):
                points[p.name] = arr
                mapped[p.name] = f"the solution entry `{key}`"
                break
        if p.name in points:
            continue
        for agent in mission.agents:
            for q, value in quantities.items():
                if q.split(".")[0] == agent.name and q in _coupled(mission, p.name):
                    points[p.name] = np.asarray(value, float)
                    mapped[p.name] = f"the solved `{q}`"
                    break
            if p.name in points:
                break
    return points


# --------------------------------------------------------------------------------------------
# the supervisor (trusted; runs inside bubblewrap when that is used)


def _supervise(config_path: str) -> int:
    import ctypes
    import resource

    cfg = json.loads(Path(config_path).read_text())
    workdir = Path(cfg["workdir"])
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
    limits = _limits(cfg)
    netns = {"ok": False}
    if cfg.get("netns"):
        netns["ok"] = _can_unshare_net()

    def preexec() -> None:
        for res, value in limits:
            resource.setrlimit(res, value)
        if netns["ok"]:
            libc.unshare(_CLONE_NEWNET)

    cmd = [sys.executable, "-s", "-B", "-m", "m3pdsl.sandbox", "run", config_path]
    with (
        open(workdir / STDOUT_FILE, "wb") as out,
        open(workdir / STDERR_FILE, "wb") as err,
    ):
        t0 = time.monotonic()
        proc = subprocess.Popen(
            cmd,
            cwd=workdir,
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=err,
            preexec_fn=preexec,
        )
    deadline = t0 + cfg["time_limit"]
    outcome = "exited"
    polls = 0
    while proc.poll() is None:
        if time.monotonic() >= deadline:
            outcome = "timeout"
            break
        polls += 1
        if polls % 2 == 0 and len(_descendants(os.getpid(), False)) > cfg["max_processes"]:
            outcome = "processes"
            break
        time.sleep(0.05)
    wall = time.monotonic() - t0
    if proc.returncode is None:
        proc.kill()
        proc.wait()
    killed = _kill_descendants()
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    report = {
        "outcome": outcome,
        "returncode": proc.returncode,
        "wall_s": round(wall, 3),
        "killed": killed,
        "max_rss_mb": round(usage.ru_maxrss / 1024, 1),
        "netns": netns["ok"],
    }
    sys.stdout.write(json.dumps(report) + "\n")
    sys.stdout.flush()
    return 0


def _limits(cfg: dict) -> list:
    import resource

    def capped(res, soft, hard=None):
        _, cur_hard = resource.getrlimit(res)
        hard = soft if hard is None else hard
        if cur_hard != resource.RLIM_INFINITY:
            soft, hard = min(soft, cur_hard), min(hard, cur_hard)
        return res, (soft, hard)

    cpu = math.ceil(cfg["time_limit"]) + 1
    out = [
        capped(resource.RLIMIT_AS, cfg["memory_mb"] << 20),
        capped(resource.RLIMIT_CPU, cpu, cpu + 2),
        capped(resource.RLIMIT_FSIZE, FILE_SIZE_LIMIT),
        capped(resource.RLIMIT_NOFILE, OPEN_FILES_LIMIT),
        capped(resource.RLIMIT_CORE, 0),
    ]
    if os.getuid() != 0:
        out.append(capped(resource.RLIMIT_NPROC, _user_tasks(os.getuid()) + 256))
    return out


def _user_tasks(uid: int) -> int:
    """The tasks (threads) the user runs now: what RLIMIT_NPROC counts."""
    n = 0
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if os.stat(f"/proc/{d}").st_uid == uid:
                    n += len(os.listdir(f"/proc/{d}/task"))
            except OSError:
                continue
    return n


def _can_unshare_net() -> bool:
    """Whether a child may unshare its network namespace (tried in a throwaway fork)."""
    import ctypes

    pid = os.fork()
    if pid == 0:
        ok = ctypes.CDLL(None, use_errno=True).unshare(_CLONE_NEWNET) == 0
        os._exit(0 if ok else 1)
    _, status = os.waitpid(pid, 0)
    return os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0


def _descendants(root: int, zombies: bool = True) -> list[int]:
    """The processes below `root` in the /proc tree (with or without zombies)."""
    children: dict[int, list[tuple[int, bytes]]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat.rsplit(b")", 1)[1].split()
        children.setdefault(int(fields[1]), []).append((int(d), fields[0]))
    out, stack = [], [root]
    while stack:
        for pid, state in children.get(stack.pop(), []):
            if zombies or state != b"Z":
                out.append(pid)
            stack.append(pid)
    return out


def _kill_descendants() -> int:
    """SIGKILL every descendant (the subreaper keeps orphans ours) and reap them; how many were
    still alive (not zombies) when the runner had ended."""
    alive = set(_descendants(os.getpid(), False))
    for _ in range(1000):
        pids = _descendants(os.getpid())
        if not pids:
            break
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        while True:
            try:
                pid, _ = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                time.sleep(0.005)
                break
    return len(alive)


# --------------------------------------------------------------------------------------------
# the runner (runs the untrusted program in its own process)


def _install_guard(workdir: str, max_spawns: int = MAX_SPAWNS) -> None:
    """An audit hook that refuses Python-level writes outside `workdir`, network sockets,
    shell command lines (`os.system`, `os.popen`, `subprocess` with `shell=True`), and starting
    more than `max_spawns` processes in all (forks and spawns of the runner and of its forked
    children, counted in memory they share)."""
    import mmap
    import socket as _socket_module

    root = os.path.realpath(workdir)
    devices = {"/dev/null", "/dev/zero", "/dev/full", "/dev/tty", "/dev/stdout", "/dev/stderr"}
    write_flags = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
    local_families = {_socket_module.AF_UNIX}
    one_path = {
        "os.remove",
        "os.rmdir",
        "os.mkdir",
        "os.truncate",
        "os.chmod",
        "os.chown",
        "os.chflags",
        "os.lchflags",
        "os.utime",
        "os.setxattr",
        "os.removexattr",
        "shutil.rmtree",
        "shutil.chown",
        "shutil.copymode",
        "shutil.copystat",
        "os.mkfifo",
        "os.mknod",
    }
    two_paths = {"os.rename", "os.link", "shutil.copyfile", "shutil.copytree", "shutil.move"}
    network = {
        "socket.getaddrinfo",
        "socket.gethostbyname",
        "socket.gethostbyname_ex",
        "socket.gethostbyaddr",
        "socket.getnameinfo",
    }
    spawning = {"os.fork", "os.forkpty", "os.posix_spawn", "subprocess.Popen"}
    watched = {"open", "socket.__new__", "os.symlink", "os.system"}
    watched |= {*one_path, *two_paths, *network, *spawning}
    realpath, join, getcwd, fspath = os.path.realpath, os.path.join, os.getcwd, os.fspath
    spawned = mmap.mmap(-1, 8)  # MAP_SHARED: one count for the runner and its forked children

    def inside(path, dir_fd=None) -> bool:
        if isinstance(path, int):
            return True
        try:
            p = fspath(path)
        except TypeError:
            return True
        if isinstance(p, bytes):
            p = p.decode("utf-8", "surrogateescape")
        if dir_fd is not None and not os.path.isabs(p):
            try:
                base = os.readlink(f"/proc/self/fd/{dir_fd}")
            except OSError:
                return False
        else:
            base = getcwd()
        full = realpath(join(base, p))
        return full == root or full.startswith(root + os.sep) or full in devices

    def refuse(what: str) -> None:
        raise PermissionError(f"m3p sandbox: {what} is not allowed here")

    def spawn(event: str, args: tuple) -> None:
        if event == "subprocess.Popen":
            executable, argv = args[0], args[1]
            if isinstance(argv, list) and argv[:2] == ["/bin/sh", "-c"] and executable == argv[0]:
                refuse("running a shell command line (subprocess with shell=True)")
        n = int.from_bytes(spawned[:8], "little") + 1
        spawned[:8] = n.to_bytes(8, "little")
        if n > max_spawns:
            refuse(f"starting more than {max_spawns} processes")

    def hook(event: str, args: tuple) -> None:
        if event not in watched:
            return
        if event == "os.system":
            refuse("running a shell command (os.system)")
        elif event in spawning:
            spawn(event, args)
        elif event == "open":
            path, mode, flags = args
            writing = (mode is not None and any(c in mode for c in "wax+")) or (
                mode is None and isinstance(flags, int) and flags & write_flags
            )
            if writing and not inside(path):
                refuse(f"writing {path!r} (outside the sandbox's working directory)")
        elif event == "socket.__new__":
            if args[1] not in local_families and args[1] != -1:
                refuse("opening a network socket")
        elif event in network:
            refuse("a network name lookup")
        elif event in one_path:
            dir_fd = args[-1] if isinstance(args[-1], int) and len(args) > 2 else None
            if not inside(args[0], dir_fd):
                refuse(f"{event} on {args[0]!r} (outside the sandbox's working directory)")
        elif event == "os.symlink":
            if not inside(args[1]):
                refuse(f"a symlink at {args[1]!r} (outside the sandbox's working directory)")
        elif event in two_paths:
            for p in args[:2]:
                if not inside(p):
                    refuse(f"{event} on {p!r} (outside the sandbox's working directory)")

    sys.addaudithook(hook)

    def popen(cmd, *args, **kwargs):
        refuse(f"running a shell command (os.popen {cmd!r})")

    os.popen = popen


class _Recorder:
    """The solves the program makes, as plain data, capped in size."""

    def __init__(self) -> None:
        self.solves: list[dict] = []
        self.budget = SOLUTION_ELEMENTS
        self.depth = 0  # inside solve_problem: its own cvxpy solves are not recorded apart

    def plain(self, v, depth: int = 0):
        if depth > 8 or self.budget <= 0:
            return None
        value = getattr(v, "value", v) if _is_cvxpy_expr(v) else v
        if value is None or isinstance(value, bool | str):
            return value if not isinstance(value, str) else value[:1000]
        if isinstance(value, int | float):
            self.budget -= 1
            return float(value) if math.isfinite(value) else None
        if hasattr(value, "tolist") and hasattr(value, "shape"):
            import numpy as np

            arr = np.asarray(value)
            if arr.dtype.kind in "biuf":
                self.budget -= arr.size
                if self.budget < 0:
                    return None
                a = arr.astype(float)
                return np.where(np.isfinite(a), a, np.nan).tolist() if a.ndim else float(a)
            return None
        if isinstance(value, list | tuple):
            return [self.plain(x, depth + 1) for x in value]
        if isinstance(value, dict):
            return {str(k): self.plain(x, depth + 1) for k, x in value.items()}
        return None

    def record(self, source: str, status, cost, solution) -> None:
        cost = self.plain(cost)
        self.solves.append(
            {
                "source": source,
                "status": None if status is None else str(status),
                "cost": cost if isinstance(cost, float) else None,
                "solution": solution,
            }
        )


def _is_cvxpy_expr(v) -> bool:
    mod = type(v).__module__ or ""
    return mod.startswith("cvxpy.") and hasattr(v, "value")


def _nan_to_none(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, list):
        return [_nan_to_none(x) for x in v]
    if isinstance(v, dict):
        return {k: _nan_to_none(x) for k, x in v.items()}
    return v


def _wrap_cvxpy(rec: _Recorder) -> None:
    import cvxpy as cp

    original = cp.Problem.solve

    def solve(self, *args, **kwargs):
        try:
            return original(self, *args, **kwargs)
        finally:
            if rec.depth == 0:
                sol = {v.name(): rec.plain(v.value) for v in self.variables()}
                rec.record("cvxpy", self.status, self.value, sol)

    solve.__doc__ = original.__doc__
    cp.Problem.solve = solve


def _wrap_solve_problem(rec: _Recorder, real):
    def solve_problem(*args, **kwargs):
        rec.depth += 1
        try:
            out = real(*args, **kwargs)
        finally:
            rec.depth -= 1
        status = cost = solution = None
        if isinstance(out, tuple) and len(out) >= 2:
            status, cost = out[0], out[1]
            if len(out) >= 3 and isinstance(out[2], dict):
                solution = rec.plain(out[2])
        if solution is None:
            var_dict = kwargs.get("var_dict", args[2] if len(args) > 2 else None)
            if isinstance(var_dict, dict):
                solution = rec.plain(var_dict)
        rec.record("solve_problem", status, cost, solution)
        return out

    solve_problem.__wrapped__ = real
    solve_problem.__doc__ = getattr(real, "__doc__", None)
    return solve_problem


def _used_names(tree: ast.AST) -> tuple[set[str], set[str]]:
    names, modules = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            names.add(node.id)
        elif isinstance(node, ast.Import):
            modules.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            modules.add(node.module.split(".")[0])
            if node.module.startswith("m3pdsl.handbook"):
                names.add("solve_problem")
    return names, modules


def _handbook_call_log() -> list:
    """The handbook session's run log: the name of every handbook call, in order."""
    session = sys.modules.get("m3pdsl.handbook.session")
    if session is None:
        return []
    return [str(name) for name in session.current().calls]


def _run(config_path: str) -> int:
    import builtins
    import traceback

    cfg = json.loads(Path(config_path).read_text())
    workdir = cfg["workdir"]
    reserve = bytearray(8 << 20)
    runner = os.getpid()
    _install_guard(workdir, int(cfg.get("max_spawns", MAX_SPAWNS)))
    report: dict[str, Any] = {
        "version": 1,
        "error": None,
        "memory": False,
        "solves": [],
        "call_log": [],
    }
    rec = _Recorder()
    handbook = None
    exit_code = 0
    program = os.path.join(workdir, PROGRAM_FILE)
    try:
        with open(program, encoding="utf-8") as f:
            source = f.read()
        tree = ast.parse(source, PROGRAM_FILE)
        code = compile(tree, PROGRAM_FILE, "exec", dont_inherit=True)
        names, modules = _used_names(tree)
        env: dict[str, Any] = {"__name__": "__main__", "__file__": program}
        env["__builtins__"] = builtins
        if names & set(PAPER_API) or "m3pdsl" in modules:
            import m3pdsl.handbook as handbook

            for n in getattr(handbook, "__all__", PAPER_API):
                if hasattr(handbook, n):
                    env[n] = getattr(handbook, n)
            if hasattr(handbook, "solve_problem"):
                wrapped = _wrap_solve_problem(rec, handbook.solve_problem)
                handbook.solve_problem = env["solve_problem"] = wrapped
                defining = sys.modules.get(getattr(wrapped.__wrapped__, "__module__", ""))
                if defining is not None and hasattr(defining, "solve_problem"):
                    defining.solve_problem = wrapped  # `from m3pdsl.handbook.solve import ...`
        if handbook is not None or "cvxpy" in modules or "cp" in names:
            import cvxpy

            _wrap_cvxpy(rec)
            env.setdefault("cp", cvxpy)
        if "np" in names:
            import numpy

            env.setdefault("np", numpy)
        sys.argv = [program]
        exec(code, env)
    except SyntaxError as err:
        report["error"] = {"type": "SyntaxError", "message": str(err.msg), "line": err.lineno}
        exit_code = 1
        traceback.print_exception(err, limit=0)
    except SystemExit as err:
        code_ = err.code
        if code_ is None or code_ == 0:
            exit_code = 0
        else:
            exit_code = code_ if isinstance(code_, int) else 1
            report["error"] = {
                "type": "SystemExit",
                "message": f"the program exited with {code_!r}",
                "line": _program_line(err.__traceback__),
            }
    except BaseException as err:
        reserve = None
        if os.getpid() != runner:  # a forked child failed (a fork bomb's, by the hundred)
            with contextlib.suppress(BaseException):
                os.write(2, f"{type(err).__name__} in process {os.getpid()}: {err}\n".encode())
            os._exit(1)
        exit_code = 1
        report["memory"] = isinstance(err, MemoryError)
        report["error"] = {
            "type": type(err).__name__,
            "message": str(err)[:4000],
            "line": _program_line(err.__traceback__),
        }
        with contextlib.suppress(MemoryError):
            traceback.print_exception(err)
    del reserve
    if os.getpid() != runner:  # a process the program forked: the runner writes the report
        os._exit(exit_code)
    report["solves"] = [dict(s, solution=_nan_to_none(s["solution"])) for s in rec.solves]
    report["call_log"] = _handbook_call_log()[:CALL_LOG_LIMIT]
    sys.stdout.flush()
    sys.stderr.flush()
    tmp = os.path.join(workdir, REPORT_FILE + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(report, f, allow_nan=False, default=lambda o: None)
    os.replace(tmp, os.path.join(workdir, REPORT_FILE))
    os._exit(exit_code)  # not waiting for threads the program left running


def _program_line(tb) -> int | None:
    line = None
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == PROGRAM_FILE:
            line = tb.tb_lineno
        tb = tb.tb_next
    return line


def _main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("supervise", "run"):
        print("usage: python -m m3pdsl.sandbox (supervise|run) CONFIG.json", file=sys.stderr)
        return 2
    if argv[0] == "supervise":
        return _supervise(argv[1])
    return _run(argv[1])


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
