"""The parent: `run_program` prepares a run, starts the janitor and the supervisor, reads back
and checks what comes out (never trusting the program's word), and cleans up."""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from m3pdsl.sandbox import isolation as iso
from m3pdsl.sandbox.child import claims_infeasible
from m3pdsl.sandbox.limits import (
    CALL_LOG_LIMIT,
    CONFIG_FILE,
    DISK_ENTRIES_LIMIT,
    DISK_LIMIT,
    ISOLATIONS,
    MAX_PROCESSES,
    MAX_SOLVES,
    MAX_SPAWNS,
    MAX_TASKS,
    MODEL_FILE,
    MODEL_LIMIT,
    MODEL_MAX_COLS,
    MODEL_MAX_NONZEROS,
    MODEL_MAX_ROWS,
    MODEL_MAX_VALUES,
    OUTPUT_LIMIT,
    PROGRAM_FILE,
    REPORT_FILE,
    REPORT_LIMIT,
    REPORT_MAX_VALUES,
    RESOLVE_TIME_LIMIT,
    STARTUP_GRACE_S,
    STDERR_FILE,
    STDOUT_FILE,
)

if TYPE_CHECKING:
    from m3pdsl.ir import models as ir


class IsolationUnavailable(RuntimeError):
    """The isolation asked for cannot be had here (bubblewrap missing or not working)."""


RLIMITS_WARNING = (
    "isolation rlimits: weaker guarantees than bubblewrap (no mount or PID namespace; the "
    "program may see the host's processes in /proc and reach host unix sockets by path)"
)


def run_program(
    path_or_source: str | os.PathLike,
    mission: ir.Mission | None = None,
    time_limit: float = 60,
    memory_mb: int = 2048,
    isolation: str = "bwrap",
) -> dict[str, Any]:
    """Run a Python program (a file, or its source text) in the sandbox; the result as a dict.

    `isolation` is ``"bwrap"`` (the default: :class:`IsolationUnavailable` where bubblewrap is
    missing or does not work here) or ``"rlimits"`` (weaker, only when asked for: see the
    package docstring); ``"auto"`` is accepted as the default's old name and means ``"bwrap"``
    (it no longer falls back). With `mission`, the program's plan is verified against it
    (`result["verification"]`). Keys of the result: status (`ok`, `error`, `timeout`,
    `memory`, `killed`), exit_code, solve_status (of the last `solve_problem` call, else of the
    last `cvxpy.Problem.solve`: an infeasibility only when the parent re-established it, else
    ``"unverified"``), solve_claimed (what the program's report says), solve_check (the
    parent's re-solve), objective and solution (the program's claims), solves, call_log,
    stdout, stderr, error (`{type, message, line}` or None), wall_s, isolation, network,
    walls (what held: user, namespaces, Landlock, seccomp), guarantees (a line for rlimits),
    leftover_processes, max_rss_mb, disk_bytes, limits_hit.
    """
    if not time_limit > 0 or not math.isfinite(time_limit):
        raise ValueError(f"time_limit must be positive seconds, got {time_limit}")
    if memory_mb < 64:
        raise ValueError(f"memory_mb must be at least 64, got {memory_mb}")
    source = _program_source(path_or_source)
    mode = _isolation_mode(isolation)
    ids = iso.sandbox_ids(mode)
    base = Path(tempfile.mkdtemp(prefix="m3p-sandbox-")).resolve()
    janitor = _start_janitor(base, ids)
    try:
        workdir = _prepare(base, source, ids)
        config = base / CONFIG_FILE
        cfg = _config(base, workdir, mode, ids, time_limit, memory_mb)
        config.write_text(json.dumps(cfg))
        os.chmod(config, 0o644)
        cmd = [sys.executable, "-s", "-B", "-m", "m3pdsl.sandbox", "supervise", str(config)]
        cmd.append(str(workdir))
        if mode == "bwrap":
            cmd = iso.bwrap_command(base, workdir, config, ids) + cmd
        t0 = time.monotonic()
        token = secrets.token_hex(16)
        sup_out, sup_err, sup_rc = _run_supervisor(
            cmd, workdir, time_limit + STARTUP_GRACE_S, token, janitor
        )
        wall = time.monotonic() - t0
        result = _collect(workdir, sup_out, sup_err, sup_rc, mode, token, time_limit)
        result["wall_s"] = round(result.get("wall_s") or wall, 3)
    finally:
        shutil.rmtree(base, ignore_errors=True)
        _stop_janitor(janitor)
    if mission is not None:
        from m3pdsl.sandbox.mapping import verify_result

        result["verification"] = verify_result(result, mission)
    return result


def format_result(result: dict, name: str = "program") -> str:
    """A short report of a run: status, the last solve, the error, the verification, and in
    rlimits mode its weaker guarantees."""
    obj = result["objective"]
    status = result["solve_status"]
    lines = [
        f"{name}: {result['status']}"
        + (f", solve {status}" if status else "")
        + (f", objective {obj:.6g}" if obj is not None else "")
        + f" ({result['wall_s']:.2f} s, isolation {result['isolation']})"
    ]
    if result.get("guarantees"):
        lines.append(f"  warning: {result['guarantees']}")
    check = result.get("solve_check") or {}
    if status == "unverified":
        lines.append(
            f"  the program claims {result.get('solve_claimed')!r}, not re-established: "
            f"{check.get('detail')}"
        )
    elif status == "infeasible" and check.get("detail"):
        lines.append(f"  infeasible re-established: {check['detail']}")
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


def _isolation_mode(mode: str) -> str:
    if mode == "auto":
        mode = "bwrap"
    if mode not in ISOLATIONS:
        raise ValueError(f"isolation must be 'bwrap' or 'rlimits', got {mode!r}")
    if mode == "bwrap" and not iso.bwrap_available():
        raise IsolationUnavailable(
            "bubblewrap is not installed or cannot confine a program here (install the "
            "Debian package `bubblewrap` and allow user namespaces, or ask for isolation "
            "'rlimits' and its weaker guarantees)"
        )
    return mode


def _prepare(base: Path, source: str, ids: tuple[int, int] | None) -> Path:
    """The run's folders: work (the program's, read-write), tmp and shm (its /tmp and /dev/shm
    under bubblewrap), etc (its passwd and group); owned by the run's user where it has one."""
    os.chmod(base, 0o711)
    workdir = base / "work"
    for d in ("work", "tmp", "shm", "etc"):
        (base / d).mkdir(mode=0o700 if d != "etc" else 0o755)
    (workdir / PROGRAM_FILE).write_text(source, encoding="utf-8")
    for name in (STDOUT_FILE, STDERR_FILE):  # the supervisor (no DAC override) opens them
        (workdir / name).touch()
    for name in (PROGRAM_FILE, STDOUT_FILE, STDERR_FILE):
        os.chmod(workdir / name, 0o644)
    if ids is not None:
        for name, text in iso.identity_files(*ids, str(workdir)).items():
            (base / "etc" / name).write_text(text)
            os.chmod(base / "etc" / name, 0o644)
        for d in ("work", "tmp", "shm"):
            os.chown(base / d, *ids)
    return workdir


def _config(base, workdir, mode, ids, time_limit, memory_mb) -> dict:
    exp = iso.exposure()
    cfg: dict[str, Any] = {
        "workdir": str(workdir),
        "time_limit": float(time_limit),
        "memory_mb": int(memory_mb),
        "mode": mode,
        "netns": mode == "rlimits" and os.geteuid() == 0,
        "uid": ids[0] if ids else None,
        "gid": ids[1] if ids else None,
        "max_processes": MAX_PROCESSES,
        "max_tasks": MAX_TASKS,
        "max_spawns": MAX_SPAWNS,
        "disk_limit": DISK_LIMIT,
        "disk_entries": DISK_ENTRIES_LIMIT,
        "seccomp": True,
    }
    if mode == "bwrap":  # the supervisor's view: the run's tmp and shm are its /tmp, /dev/shm
        cfg["disk"] = [str(workdir), "/tmp", "/dev/shm"]
        cfg["skip"] = [p for p in exp.read_only if p.startswith("/tmp/")] + [str(workdir)]
        cfg["skip"] += [link for _, link in exp.symlinks if link.startswith("/tmp/")]
    else:
        cfg["disk"] = [str(workdir)]
        cfg["skip"] = []
        cfg["landlock"] = {
            "read": [*exp.read_only, "/proc", str(base / CONFIG_FILE)],
            "write": [str(workdir)],
            "devices": ["/dev/null", "/dev/zero", "/dev/full", "/dev/random", "/dev/urandom"],
        }
    return cfg


def _child_env(workdir: Path) -> dict[str, str]:
    wd = str(workdir)
    bins = [os.path.join(sys.prefix, "bin"), os.path.dirname(os.path.realpath(sys.executable))]
    return {
        "PATH": ":".join(dict.fromkeys(bins)),
        "HOME": wd,
        "USER": "sandbox",
        "LOGNAME": "sandbox",
        "TMPDIR": wd,
        "TMP": wd,
        "TEMP": wd,
        "PYTHONPATH": iso.exposure().package_root,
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
        "CVXPY_DEFAULT_TO_COMMERCIAL_SOLVERS": "0",
        "M3P_SANDBOX": "1",
    }


def _start_janitor(base: Path, ids: tuple[int, int] | None) -> tuple[subprocess.Popen, int]:
    """The janitor (janitor.py), in a session of its own, and the write end of its pipe."""
    r, w = os.pipe()
    try:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-I",
                "-S",
                str(Path(__file__).with_name("janitor.py")),
                str(base),
                str(ids[0] if ids else -1),
            ],
            stdin=r,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    except BaseException:
        os.close(w)
        shutil.rmtree(base, ignore_errors=True)
        raise
    finally:
        os.close(r)
    return proc, w


def _stop_janitor(janitor: tuple[subprocess.Popen, int]) -> None:
    proc, w = janitor
    with contextlib.suppress(OSError):
        os.close(w)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _run_supervisor(
    cmd: list[str], workdir: Path, timeout: float, token: str, janitor
) -> tuple[bytes, bytes, int]:
    r, w = os.pipe()  # the supervisor's stdin: the token, then held open (its parent's life)
    os.write(w, token.encode() + b"\n")
    try:
        proc = subprocess.Popen(
            cmd,
            cwd=workdir,
            env=_child_env(workdir),
            stdin=r,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
    finally:
        os.close(r)
    try:
        with contextlib.suppress(OSError):
            os.write(janitor[1], f"pgid {proc.pid}\n".encode())
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            _killpg(proc.pid)
            out, err = proc.communicate()
            err += b"\nm3p sandbox: the supervisor did not finish in time and was killed\n"
        finally:
            _killpg(proc.pid)
    finally:
        os.close(w)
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
                data = f.read(limit)
            else:
                head = f.read(limit // 2)
                f.seek(size - limit // 2)
                tail = f.read(limit // 2)
                cut = size - len(head) - len(tail)
                data = head + f"\n[... {cut} bytes cut ...]\n".encode() + tail
    except OSError:
        return ""
    return data.decode("utf-8", errors="replace")


_LIMIT_ERRORS = {
    "timeout": ("timeout", "TimeLimit", "the program ran past its time limit and was killed"),
    "processes": (
        "killed",
        "ProcessLimit",
        f"the program had more than {MAX_PROCESSES} live processes",
    ),
    "threads": ("killed", "ThreadLimit", f"the program had more than {MAX_TASKS} threads"),
    "disk": (
        "killed",
        "DiskLimit",
        f"the program wrote more than {DISK_LIMIT >> 20} MiB or {DISK_ENTRIES_LIMIT} files "
        "(its working directory, /tmp and /dev/shm together), or made a folder there that "
        "cannot be measured",
    ),
}


def _walls(mode: str, sup: dict | None) -> dict:
    sup = sup or {}
    uid = sup.get("uid")
    if uid is None:
        user = None
    elif uid == 0:
        user = "root without capabilities"
    elif uid == os.geteuid():
        user = "the parent's user"
    else:
        user = "its own"
    return {
        "mount_namespace": mode == "bwrap",
        "pid_namespace": mode == "bwrap",
        "network_namespace": mode == "bwrap" or bool(sup.get("netns")),
        "user": user,
        "landlock": int(sup.get("landlock") or 0),
        "seccomp": bool(sup.get("seccomp")),
    }


def _collect(
    workdir: Path,
    sup_out: bytes,
    sup_err: bytes,
    sup_rc: int,
    mode: str,
    token: str,
    time_limit: float,
) -> dict:
    """The result from the supervisor's and the runner's reports, each validated."""
    result: dict[str, Any] = {
        "status": "error",
        "exit_code": None,
        "solve_status": None,
        "solve_claimed": None,
        "solve_check": None,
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
        "walls": _walls(mode, None),
        "guarantees": RLIMITS_WARNING if mode == "rlimits" else None,
        "leftover_processes": 0,
        "max_rss_mb": None,
        "disk_bytes": None,
        "limits_hit": None,
    }
    sup = _supervisor_report(sup_out, token)
    if sup is None or sup["outcome"] == "setup":
        text = sup_err.decode("utf-8", errors="replace").strip()[-2000:]
        if sup is not None:
            text = sup["message"] or text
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
    result["disk_bytes"] = sup["disk_bytes"]
    result["walls"] = _walls(mode, sup)
    if result["walls"]["network_namespace"]:
        result["network"] = "namespace"
    rc = sup["returncode"]
    result["exit_code"] = rc

    report, problem = _runner_report(workdir / REPORT_FILE)
    if report is not None:
        result["solves"] = report["solves"]
        result["call_log"] = report["call_log"]
        last = _last_solve(report["solves"])
        if last is not None:
            result["solve_claimed"] = last["status"]
            result["solve_status"] = last["status"]
            result["objective"] = last["cost"]
            result["solution"] = last["solution"]
            if claims_infeasible(last["status"]):
                check = recheck_infeasible(workdir, last, time_limit)
                result["solve_check"] = check
                result["solve_status"] = (
                    "infeasible" if check["status"] == "infeasible" else "unverified"
                )
        result["error"] = report["error"]

    outcome = sup["outcome"]
    if outcome == "exited" and rc is not None and rc == -signal.SIGXCPU:
        outcome = "timeout"
    if outcome in _LIMIT_ERRORS:
        status, kind, message = _LIMIT_ERRORS[outcome]
        result["status"] = status
        result["limits_hit"] = outcome
        result["error"] = {"type": kind, "message": message, "line": None}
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


def _supervisor_report(raw: bytes, token: str) -> dict | None:
    try:
        line = raw.decode("utf-8").strip().splitlines()[-1]
        obj = json.loads(line[:100_000])
    except (UnicodeDecodeError, IndexError, ValueError, RecursionError):
        return None
    if not isinstance(obj, dict) or not secrets.compare_digest(str(obj.get("token")), token):
        return None
    if obj.get("outcome") not in ("exited", "timeout", "processes", "threads", "disk", "setup"):
        return None
    rc = obj.get("returncode")
    if rc is not None and not isinstance(rc, int):
        return None

    def count(key):
        v = obj.get(key)
        return v if isinstance(v, int) and not isinstance(v, bool) else None

    return {
        "outcome": obj["outcome"],
        "message": str(obj.get("message") or "")[:2000],
        "returncode": rc,
        "wall_s": _number(obj.get("wall_s")),
        "killed": count("killed") or 0,
        "max_rss_mb": _number(obj.get("max_rss_mb")),
        "netns": obj.get("netns") is True,
        "uid": count("uid"),
        "landlock": count("landlock") or 0,
        "seccomp": obj.get("seccomp") is True,
        "disk_bytes": count("disk_bytes"),
    }


def _number(x) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    return float(x) if math.isfinite(x) else None


def _read_json(path: Path, limit: int, max_values: int, what: str) -> tuple[Any, str]:
    """A JSON file the sandbox wrote, read only when it is at most `limit` bytes and holds at
    most about `max_values` values (its commas, counted before parsing: the parser's memory
    and the checks' time stay bounded whatever the program wrote)."""
    try:
        with _open_regular(path) as f:
            raw = f.read(limit + 1)
    except FileNotFoundError:
        return None, f"there is no {what}"
    except OSError as err:
        return None, f"the {what} cannot be read ({err})"
    if len(raw) > limit:
        return None, f"the {what} is more than the {limit} bytes read"
    if raw.count(b",") > max_values:
        return None, f"the {what} holds more than {max_values} values"
    try:
        return json.loads(raw.decode("utf-8")), ""
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        return None, f"the {what} is not JSON ({str(err)[:200]})"


def _runner_report(path: Path) -> tuple[dict | None, str]:
    """The runner's report, validated; (None, why) when it is missing or malformed."""
    obj, why = _read_json(path, REPORT_LIMIT, REPORT_MAX_VALUES, "report")
    if obj is None:
        if why == "there is no report":
            why += " (the program exited early or was killed)"
        return None, why
    try:
        return _validate_report(obj), ""
    except (TypeError, ValueError, RecursionError) as err:
        return None, f"the report is malformed: {err}"


def _expect(cond: bool, what: str) -> None:
    if not cond:
        raise ValueError(what)


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _validate_report(obj) -> dict:
    _expect(isinstance(obj, dict) and obj.get("version") == 1, "not a version 1 report object")
    err = obj.get("error")
    if err is not None:
        _expect(isinstance(err, dict), "`error` is not an object")
        _expect(isinstance(err.get("type"), str), "`error.type` is not a string")
        _expect(isinstance(err.get("message"), str), "`error.message` is not a string")
        line = err.get("line")
        _expect(line is None or _int(line), "line")
        err = {"type": err["type"][:200], "message": err["message"][:4000], "line": line}
    solves = obj.get("solves")
    _expect(isinstance(solves, list), "`solves` is not a list")
    _expect(len(solves) <= MAX_SOLVES, f"more than {MAX_SOLVES} solves")
    clean = []
    for k, s in enumerate(solves):
        _expect(isinstance(s, dict), "a solve is not an object")
        _expect(s.get("source") in ("solve_problem", "cvxpy"), "a solve has an unknown source")
        status = s.get("status")
        _expect(status is None or isinstance(status, str), "a solve's status is not a string")
        sol = s.get("solution")
        _expect(sol is None or isinstance(sol, dict), "a solution is not an object")
        if sol is not None:
            sol = {str(k_)[:200]: _validate_value(v, 0) for k_, v in sol.items()}
        sid = s.get("id", k)
        _expect(_int(sid) and 0 <= sid < 10**12, "a solve's id is not a count")
        model = s.get("model")
        _expect(model is None or model is True or isinstance(model, str), "a solve's model")
        clean.append(
            {
                "id": sid,
                "source": s["source"],
                "status": status[:100] if status is not None else None,
                "cost": _number(s.get("cost")),
                "solution": sol,
                "model": model[:500] if isinstance(model, str) else model,
            }
        )
    log = obj.get("call_log")
    _expect(isinstance(log, list), "`call_log` is not a list")
    _expect(len(log) <= CALL_LOG_LIMIT, f"more than {CALL_LOG_LIMIT} call-log entries")
    _expect(all(isinstance(e, str) for e in log), "a call-log entry is not a string")
    log = [e[:200] for e in log]
    return {"error": err, "solves": clean, "call_log": log, "memory": obj.get("memory") is True}


def _validate_value(v, depth: int):
    _expect(depth <= 8, "a solution value is nested more than 8 deep")
    if v is None or isinstance(v, bool):
        return v
    if isinstance(v, str):
        return v[:1000]
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, int):
        return float(v) if abs(v) < 2**1023 else None
    if isinstance(v, list):
        if all(type(x) is float for x in v):  # the common case, fast (JSON has no inf or NaN)
            return v
        return [_validate_value(x, depth + 1) for x in v]
    if isinstance(v, dict):
        return {str(k)[:200]: _validate_value(x, depth + 1) for k, x in v.items()}
    raise ValueError(f"a solution value of type {type(v).__name__}")


# --------------------------------------------------------------------------------------------
# re-establishing a claimed infeasibility


def recheck_infeasible(workdir: Path, solve: dict, time_limit: float) -> dict:
    """Re-solve the model the runner recorded for a solve that claims infeasibility, with HiGHS
    in this (trusted) process: ``{"status": "infeasible" | "feasible" | "unknown", "detail",
    "model": {rows, cols, nonzeros, integers} or None}``. Only ``"infeasible"`` confirms the
    claim; and then only of the recorded model, whatever the program was asked to solve."""
    out: dict[str, Any] = {"status": "unknown", "detail": "", "model": None}
    if solve.get("model") is not True:
        why = solve.get("model") if isinstance(solve.get("model"), str) else None
        out["detail"] = why or "the program's report records no model for this solve"
        return out
    path = workdir / MODEL_FILE.format(id=int(solve["id"]))
    obj, why = _read_json(path, MODEL_LIMIT, MODEL_MAX_VALUES, "model")
    if obj is None:
        out["detail"] = why
        return out
    try:
        model, summary = model_from_record(obj)
    except (TypeError, ValueError, KeyError) as err:
        out["detail"] = f"the recorded model is malformed: {str(err)[:300]}"
        return out
    out["model"] = summary
    from m3pdsl.backends import SolverError, Status
    from m3pdsl.backends import solve as backend_solve

    limit = min(RESOLVE_TIME_LIMIT, max(2.0, float(time_limit)))
    try:
        res = backend_solve(model, backend="direct", solver="highs", time_limit=limit, threads=1)
    except (SolverError, ValueError) as err:
        out["detail"] = f"HiGHS could not take the recorded model: {str(err)[:300]}"
        return out
    if res.status is Status.INFEASIBLE:
        out["status"] = "infeasible"
        out["detail"] = (
            f"HiGHS proves the recorded model infeasible ({summary['rows']} rows, "
            f"{summary['cols']} columns, {summary['integers']} integer)"
        )
    elif res.status.has_solution:
        out["status"] = "feasible"
        out["detail"] = "HiGHS finds a point of the recorded model: it is feasible"
    else:
        out["detail"] = (
            f"HiGHS did not decide the recorded model within {limit:g} s ({res.message})"
        )
    return out


def model_from_record(obj: dict):
    """The runner's linear record (`child.linear_model`) as a FlatModel with no objective,
    checked entry by entry and against the sizes the parent re-solves; and its summary."""
    import numpy as np
    import scipy.sparse as sp

    from m3pdsl.model import FlatModel

    _expect(isinstance(obj, dict) and obj.get("version") == 1, "not a version 1 model")
    n, m, zero = obj.get("cols"), obj.get("rows"), obj.get("zero")
    _expect(_int(n) and 0 < n <= MODEL_MAX_COLS, f"columns not in 1..{MODEL_MAX_COLS}")
    _expect(_int(m) and 0 <= m <= MODEL_MAX_ROWS, f"rows not in 0..{MODEL_MAX_ROWS}")
    _expect(_int(zero) and 0 <= zero <= m, "the equality count is not in 0..rows")

    def ints(key, length=None, lo=0, hi=None):
        v = obj.get(key)
        _expect(isinstance(v, list) and all(_int(x) for x in v), f"`{key}` is not integers")
        _expect(length is None or len(v) == length, f"`{key}` has the wrong length")
        a = np.asarray(v, dtype=np.int64)
        _expect(a.size == 0 or (a.min() >= lo and (hi is None or a.max() < hi)), f"`{key}` range")
        return a

    def floats(key, length, none_as):
        v = obj.get(key)
        _expect(isinstance(v, list) and len(v) == length, f"`{key}` has the wrong length")
        ok = all(x is None or (isinstance(x, int | float) and not isinstance(x, bool)) for x in v)
        _expect(ok, f"`{key}` is not numbers")
        a = np.asarray([none_as if x is None else x for x in v], dtype=float)
        _expect(bool(np.all(~np.isnan(a))), f"`{key}` has NaN")
        return a

    indptr = ints("indptr", m + 1, 0, MODEL_MAX_NONZEROS + 1)
    nnz = int(indptr[-1])
    _expect(indptr[0] == 0 and bool(np.all(np.diff(indptr) >= 0)), "`indptr` is not monotone")
    indices = ints("indices", nnz, 0, n)
    data = floats("data", nnz, math.nan)
    b = floats("b", m, math.nan)
    _expect(bool(np.all(np.isfinite(data)) and np.all(np.isfinite(b))), "infinite coefficients")
    lb = floats("lb", n, -math.inf)
    ub = floats("ub", n, math.inf)
    integer = ints("integer", None, 0, n)
    binary = ints("binary", None, 0, n)
    kind = np.zeros(n, dtype=np.int8)
    kind[integer] = 1
    kind[binary] = 2
    order = np.argsort(kind, kind="stable")  # continuous, integer, binary columns in turn
    A = sp.csr_matrix((data, indices, indptr), shape=(m, n))[:, order]
    model = FlatModel("recorded")
    names = ("continuous", "integer", "binary")
    for k in range(3):
        cols = order[kind[order] == k]
        if cols.size:
            model.add_vars(f"x_{names[k]}", cols.size, names[k], lb=lb[cols], ub=ub[cols])
    if zero:
        model.add_rows("equalities", A[:zero], "==", b[:zero])
    if m > zero:
        model.add_rows("inequalities", A[zero:], "<=", b[zero:])
    summary = {"rows": m, "cols": n, "nonzeros": nnz, "integers": int((kind > 0).sum())}
    return model, summary
