"""The supervisor: trusted code that starts the runner confined and limited, watches it, and
kills everything it started when it ends, runs out of time or over a limit, or when the parent
goes away. Its report goes to the parent on its own stdout, with the parent's token."""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import select
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

from m3pdsl.sandbox import isolation
from m3pdsl.sandbox.limits import (
    DISK_ENTRIES_LIMIT,
    DISK_LIMIT,
    DISK_POLL_S,
    FILE_SIZE_LIMIT,
    MAX_PROCESSES,
    MAX_TASKS,
    OPEN_FILES_LIMIT,
    POLL_S,
    STDERR_FILE,
    STDOUT_FILE,
)

_PR_SET_CHILD_SUBREAPER = 36
_CLONE_NEWNET = 0x40000000
OUTCOMES = ("exited", "timeout", "processes", "threads", "disk", "setup")


def supervise(config_path: str) -> int:
    import resource

    isolation.not_dumpable()
    token = _read_token()
    cfg = json.loads(Path(config_path).read_text())
    workdir = Path(cfg["workdir"])
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
    ids = (cfg["uid"], cfg["gid"]) if cfg.get("uid") is not None else None
    limits = _limits(cfg, ids)
    walls = {"uid": ids[0] if ids else os.geteuid(), "netns": False, "landlock": 0}
    walls["seccomp"] = False
    if cfg.get("netns"):
        walls["netns"] = _can_unshare_net()
    program = isolation.seccomp_filter() if cfg.get("seccomp", True) else None
    seccomp = isolation.Seccomp(program) if program is not None else None
    ruleset = None
    land = cfg.get("landlock")
    if land:
        try:
            ruleset = isolation.landlock_ruleset(land["read"], land["write"], land["devices"])
        except OSError as exc:
            _report(token, {"outcome": "setup", "message": f"Landlock: {exc}"[:2000]})
            return 0
        walls["landlock"] = isolation.landlock_abi() if ruleset is not None else 0
    walls["seccomp"] = seccomp is not None
    root = os.geteuid() == 0

    def preexec() -> None:
        for res, value in limits:
            resource.setrlimit(res, value)
        if walls["netns"]:
            libc.unshare(_CLONE_NEWNET)
        isolation.no_new_privs()
        if ruleset is not None:
            isolation.landlock_restrict(ruleset)
        if ids is not None:
            isolation.become(*ids)
        elif root:
            isolation.drop_capabilities()
        isolation.die_with_parent()
        if seccomp is not None:
            seccomp.install()

    cmd = [sys.executable, "-s", "-B", "-m", "m3pdsl.sandbox", "run", config_path, str(workdir)]
    t0 = time.monotonic()
    try:
        with (
            open(workdir / STDOUT_FILE, "wb") as out,
            open(workdir / STDERR_FILE, "wb") as err,
        ):
            proc = subprocess.Popen(
                cmd,
                cwd=workdir,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=err,
                preexec_fn=preexec,
            )
    except (OSError, subprocess.SubprocessError) as exc:
        _report(token, {"outcome": "setup", "message": f"{type(exc).__name__}: {exc}"[:2000]})
        return 0
    finally:
        if ruleset is not None:
            os.close(ruleset)
    deadline = t0 + cfg["time_limit"]
    outcome = "exited"
    polls = 0
    next_disk = t0
    peak = {"tasks": 0, "processes": 0, "disk_bytes": 0, "disk_entries": 0}
    max_procs = int(cfg.get("max_processes", MAX_PROCESSES))
    max_tasks = int(cfg.get("max_tasks", MAX_TASKS))
    while proc.poll() is None:
        now = time.monotonic()
        if now >= deadline:
            outcome = "timeout"
            break
        polls += 1
        if polls % 2 == 0:
            live = [t for t in _tree(os.getpid()) if t[1] != b"Z"]
            tasks = sum(t[2] for t in live)
            peak["processes"] = max(peak["processes"], len(live))
            peak["tasks"] = max(peak["tasks"], tasks)
            if len(live) > max_procs:
                outcome = "processes"
                break
            if tasks > max_tasks:
                outcome = "threads"
                break
        if now >= next_disk:
            next_disk = now + DISK_POLL_S
            used, entries, over = disk_usage(cfg)
            peak["disk_bytes"] = max(peak["disk_bytes"], used)
            peak["disk_entries"] = max(peak["disk_entries"], entries)
            if over:
                outcome = "disk"
                break
        if _parent_gone(POLL_S):
            _end(proc)
            return 0  # nobody to report to; the parent's janitor removes the directory
    wall = time.monotonic() - t0
    killed = _end(proc)
    if outcome == "exited":  # what it left behind counts too
        used, entries, over = disk_usage(cfg)
        peak["disk_bytes"] = max(peak["disk_bytes"], used)
        peak["disk_entries"] = max(peak["disk_entries"], entries)
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    _report(
        token,
        {
            "outcome": outcome,
            "returncode": proc.returncode,
            "wall_s": round(wall, 3),
            "killed": killed,
            "max_rss_mb": round(usage.ru_maxrss / 1024, 1),
            **walls,
            **peak,
        },
    )
    return 0


def _read_token() -> str:
    """The parent's token: the first line on stdin (a pipe the parent keeps open)."""
    data = b""
    while not data.endswith(b"\n") and len(data) < 200:
        ready, _, _ = select.select([0], [], [], 10)
        if not ready:
            break
        chunk = os.read(0, 200 - len(data))
        if not chunk:
            break
        data += chunk
    return data.decode("ascii", "replace").strip()


def _parent_gone(timeout: float) -> bool:
    """Wait up to `timeout` on the pipe from the parent; True when it is closed (the parent
    died or gave up)."""
    try:
        ready, _, _ = select.select([0], [], [], timeout)
        return bool(ready) and os.read(0, 64) == b""
    except OSError:
        return True


def _report(token: str, fields: dict) -> None:
    sys.stdout.write(json.dumps({"token": token, **fields}) + "\n")
    sys.stdout.flush()


def _end(proc: subprocess.Popen) -> int:
    if proc.returncode is None:
        proc.kill()
        proc.wait()
    return _kill_descendants()


def _limits(cfg: dict, ids: tuple[int, int] | None) -> list:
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
    tasks = int(cfg.get("max_tasks", MAX_TASKS))
    if ids is not None:  # a user of its own: RLIMIT_NPROC counts the program's tasks only
        out.append(capped(resource.RLIMIT_NPROC, tasks))
    elif os.getuid() != 0:
        out.append(capped(resource.RLIMIT_NPROC, _user_tasks(os.getuid()) + tasks))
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
    pid = os.fork()
    if pid == 0:
        ok = ctypes.CDLL(None, use_errno=True).unshare(_CLONE_NEWNET) == 0
        os._exit(0 if ok else 1)
    _, status = os.waitpid(pid, 0)
    return os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0


def _tree(root: int) -> list[tuple[int, bytes, int]]:
    """(pid, state, threads) of every process below `root` in the /proc tree."""
    children: dict[int, list[tuple[int, bytes, int]]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat", "rb") as f:
                st = f.read()
        except OSError:
            continue
        fields = st.rsplit(b")", 1)[1].split()
        threads = int(fields[17]) if len(fields) > 17 else 1
        children.setdefault(int(fields[1]), []).append((int(d), fields[0], threads))
    out, stack = [], [root]
    while stack:
        for entry in children.get(stack.pop(), []):
            out.append(entry)
            stack.append(entry[0])
    return out


def _kill_descendants() -> int:
    """SIGKILL every descendant (the subreaper keeps orphans ours) and reap them; how many were
    still alive (not zombies) when the runner had ended."""
    me = os.getpid()
    alive = {t[0] for t in _tree(me) if t[1] != b"Z"}
    for _ in range(1000):
        pids = [t[0] for t in _tree(me)]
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


def disk_usage(cfg: dict) -> tuple[int, int, bool]:
    """(bytes on disk, entries, over a limit) of the folders the program may write
    (`cfg["disk"]`), never following a link nor entering a folder in `cfg["skip"]` (the
    sandbox's read-only binds below its /tmp); a folder it cannot read counts as over."""
    limit = int(cfg.get("disk_limit", DISK_LIMIT))
    max_entries = int(cfg.get("disk_entries", DISK_ENTRIES_LIMIT))
    skip = set(cfg.get("skip", []))
    used = entries = 0
    stack = [p for p in cfg.get("disk", [cfg["workdir"]]) if os.path.isdir(p)]
    roots = set(stack)
    while stack:
        d = stack.pop()
        try:
            it = os.scandir(d)
        except OSError:
            return used, entries, True
        with it:
            for e in it:
                if e.path in skip or e.path in roots:
                    continue
                entries += 1
                try:
                    st = e.stat(follow_symlinks=False)
                except OSError:
                    continue
                used += st.st_blocks * 512
                if stat.S_ISDIR(st.st_mode):
                    stack.append(e.path)
                if used > limit or entries > max_entries:
                    return used, entries, True
    return used, entries, False
