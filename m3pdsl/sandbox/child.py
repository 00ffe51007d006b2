"""The runner: runs the untrusted program in its own process and writes what it did as a report.

Everything here runs inside the program's process, so nothing here is a wall: the guard is a
guard against accidents, and the report is the program's own word (the parent checks it).
"""

from __future__ import annotations

import ast
import contextlib
import json
import math
import os
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

from m3pdsl.sandbox.limits import (
    CALL_LOG_LIMIT,
    MAX_SOLVES,
    MAX_SPAWNS,
    MODEL_FILE,
    MODEL_MAX_COLS,
    MODEL_MAX_NONZEROS,
    MODEL_MAX_ROWS,
    PROGRAM_FILE,
    REPORT_FILE,
    SOLUTION_ELEMENTS,
)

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

SHELLS = frozenset({"sh", "bash", "dash", "ash", "zsh", "ksh", "mksh", "csh", "tcsh", "fish"})
SHELLS |= {"busybox", "toybox"}


def claims_infeasible(status: Any) -> bool:
    """Whether a solve status says the problem has no solution (what the parent re-solves)."""
    return isinstance(status, str) and "infeasible" in status.lower()


# --------------------------------------------------------------------------------------------
# the guard


def install_guard(workdir: str, max_spawns: int = MAX_SPAWNS) -> None:
    """An audit hook that refuses Python-level writes outside `workdir` (with or without a
    dir_fd), network sockets and name lookups, running a shell (`os.system`, `os.popen`,
    `subprocess` with `shell=True`, or any shell executable), and starting more than
    `max_spawns` processes in all (forks and spawns of the runner and of its forked children,
    counted in memory they share)."""
    import mmap
    import socket as _socket_module

    root = os.path.realpath(workdir)
    devices = {"/dev/null", "/dev/zero", "/dev/full", "/dev/tty", "/dev/stdout", "/dev/stderr"}
    write_flags = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_TRUNC | os.O_APPEND
    local_families = {_socket_module.AF_UNIX}
    # event -> the index of its dir_fd argument (None: it has none)
    one_path = {
        "os.remove": 1,
        "os.rmdir": 1,
        "os.mkdir": 2,
        "os.truncate": None,
        "os.chmod": 2,
        "os.chown": 3,
        "os.chflags": None,
        "os.lchflags": None,
        "os.utime": 3,
        "os.setxattr": None,
        "os.removexattr": None,
        "os.mkfifo": 2,
        "os.mknod": 3,
        "shutil.rmtree": 1,
        "shutil.chown": None,
        "shutil.copymode": None,
        "shutil.copystat": None,
    }
    two_paths = {"os.rename", "os.link", "shutil.copyfile", "shutil.copytree", "shutil.move"}
    network = {
        "socket.getaddrinfo",
        "socket.gethostbyname",
        "socket.gethostbyname_ex",
        "socket.gethostbyaddr",
        "socket.getnameinfo",
    }
    spawning = {"os.fork", "os.forkpty", "os.posix_spawn", "subprocess.Popen", "os.spawn"}
    execs = {"os.exec", "os.posix_spawn", "subprocess.Popen", "os.spawn"}
    watched = {"open", "socket.__new__", "os.symlink", "os.system", "os.exec"}
    watched |= {*one_path, *two_paths, *network, *spawning}
    realpath, join, getcwd, fspath = os.path.realpath, os.path.join, os.getcwd, os.fspath
    basename, isabs = os.path.basename, os.path.isabs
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
        if isinstance(dir_fd, int) and dir_fd >= 0 and not isabs(p):  # -1 in events: none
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

    def name(x) -> str:
        try:
            p = fspath(x)
        except TypeError:
            return ""
        return basename(p.decode("utf-8", "replace") if isinstance(p, bytes) else p)

    def no_shell(event: str, args: tuple) -> None:
        if event == "os.spawn":
            exe, argv = args[1], args[2]
        else:
            exe, argv = args[0], args[1]
        first = argv[0] if isinstance(argv, list | tuple) and argv else None
        if name(exe) in SHELLS or name(first) in SHELLS:
            what = "with shell=True" if event == "subprocess.Popen" else f"({event})"
            refuse(f"running a shell command line {what}")

    def spawn() -> None:
        n = int.from_bytes(spawned[:8], "little") + 1
        spawned[:8] = n.to_bytes(8, "little")
        if n > max_spawns:
            refuse(f"starting more than {max_spawns} processes")

    def hook(event: str, args: tuple) -> None:
        if event not in watched:
            return
        if event == "os.system":
            refuse("running a shell command (os.system)")
        if event in execs:
            no_shell(event, args)
        if event in spawning:
            spawn()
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
            at = one_path[event]
            dir_fd = args[at] if at is not None and len(args) > at else None
            if not inside(args[0], dir_fd):
                refuse(f"{event} on {args[0]!r} (outside the sandbox's working directory)")
        elif event == "os.symlink":
            if not inside(args[1], args[2] if len(args) > 2 else None):
                refuse(f"a symlink at {args[1]!r} (outside the sandbox's working directory)")
        elif event in two_paths:
            fds = [*args[2:4], None, None] if event in ("os.rename", "os.link") else [None] * 2
            for p, fd in zip(args[:2], fds[:2], strict=False):
                if not inside(p, fd):
                    refuse(f"{event} on {p!r} (outside the sandbox's working directory)")

    sys.addaudithook(hook)

    def popen(cmd, *args, **kwargs):
        refuse(f"running a shell command (os.popen {cmd!r})")

    real_open = os.open

    def guarded_open(path, flags, mode=0o777, *, dir_fd=None):
        # the audit event of os.open does not carry its dir_fd
        if isinstance(dir_fd, int) and flags & write_flags and not inside(path, dir_fd):
            refuse(f"writing {path!r} (outside the sandbox's working directory)")
        return real_open(path, flags, mode, dir_fd=dir_fd)

    os.popen = popen
    os.open = guarded_open


# --------------------------------------------------------------------------------------------
# what the program solves


class Recorder:
    """The solves the program makes, as plain data, capped in size; for each solve that claims
    infeasibility, its constraints as a linear model in a file of its own (`MODEL_FILE`), for
    the parent to re-solve."""

    def __init__(self, workdir: str, deadline: float) -> None:
        self.solves: deque[dict] = deque(maxlen=MAX_SOLVES)
        self.count = 0
        self.budget = SOLUTION_ELEMENTS
        self.depth = 0  # inside solve_problem: its own cvxpy solves are not recorded apart
        self.workdir = workdir
        self.deadline = deadline
        self.model_files: dict[str, str] = {}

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

    def record(self, source: str, status, cost, solution, constraints=None) -> None:
        cost = self.plain(cost)
        status = None if status is None else str(status)
        model = None
        if claims_infeasible(status):
            model = self._record_model(source, constraints)
        self.solves.append(
            {
                "id": self.count,
                "source": source,
                "status": status,
                "cost": cost if isinstance(cost, float) else None,
                "solution": solution,
                "model": model,
            }
        )
        self.count += 1

    def _record_model(self, source: str, constraints) -> bool | str:
        """True when the model is in its file, else why not."""
        if constraints is None:
            return "the solve's constraints are not known"
        if time.monotonic() > self.deadline:
            return "too little of the time limit was left to record the model"
        try:
            model = linear_model(constraints)
        except Exception as err:  # the program's objects: anything can go wrong
            return f"the constraints could not be recorded ({type(err).__name__}: {err})"[:500]
        if isinstance(model, str):
            return model
        path = os.path.join(self.workdir, MODEL_FILE.format(id=self.count))
        try:
            with open(path + ".tmp", "w", encoding="utf-8") as f:
                json.dump(model, f, allow_nan=False)
            os.replace(path + ".tmp", path)
        except (OSError, ValueError) as err:
            return f"the model could not be written ({err})"[:500]
        old = self.model_files.get(source)
        if old is not None:
            with contextlib.suppress(OSError):
                os.remove(old)
        self.model_files[source] = path
        return True


def linear_model(constraints) -> dict | str:
    """The constraints as `lb <= x <= ub`, `A x == b` (the first `zero` rows) and `A x <= b`
    (the rest), with integer and binary columns (CVXPY's canonical form for HiGHS), or why they
    cannot be (not linear, over the sizes the parent re-solves)."""
    import cvxpy as cp
    import numpy as np
    import scipy.sparse as sp

    cons = list(constraints)
    rows = sum(int(getattr(c, "size", 1) or 1) for c in cons)
    if rows > MODEL_MAX_ROWS:
        return f"the model has more than {MODEL_MAX_ROWS} rows"
    if not cons:
        return "the solve has no constraints"
    prob = cp.Problem(cp.Minimize(0), cons)
    try:
        data, _, _ = prob.get_problem_data(cp.HIGHS)
    except cp.error.SolverError as err:
        return f"not a linear model (it cannot be re-solved with HiGHS: {err})"[:500]
    A = sp.csr_matrix(data["A"])
    dims = data["dims"]
    m, n = A.shape
    if int(dims.zero) + int(dims.nonneg) != m:
        return "not a linear model (it has conic constraints)"
    if n > MODEL_MAX_COLS or m > MODEL_MAX_ROWS or A.nnz > MODEL_MAX_NONZEROS:
        return (
            f"the model ({m} rows, {n} columns, {A.nnz} nonzeros) is over the sizes the "
            f"parent re-solves ({MODEL_MAX_ROWS}, {MODEL_MAX_COLS}, {MODEL_MAX_NONZEROS})"
        )

    def bound(v, default):
        if v is None:
            return [None] * n
        a = np.asarray(v, float).reshape(-1)
        return [None if not math.isfinite(x) else float(x) for x in a]

    return {
        "version": 1,
        "cols": n,
        "rows": m,
        "zero": int(dims.zero),
        "lb": bound(data.get("lower_bounds"), -math.inf),
        "ub": bound(data.get("upper_bounds"), math.inf),
        "integer": sorted(int(i) for i in data.get("int_vars_idx", [])),
        "binary": sorted(int(i) for i in data.get("bool_vars_idx", [])),
        "indptr": A.indptr.tolist(),
        "indices": A.indices.tolist(),
        "data": A.data.astype(float).tolist(),
        "b": np.asarray(data["b"], float).tolist(),
    }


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


def prefer_open_solvers() -> None:
    """CVXPY's default choice without commercial solvers first: MOSEK (which drake brings,
    unlicensed) and Gurobi (a size-limited licence) are never picked by a plain `solve()`;
    HiGHS takes a MILP, SCIP an MIQP, Clarabel an LP or SOCP, OSQP a QP."""
    import cvxpy

    cvxpy.settings.DEFAULT_TO_COMMERCIAL_SOLVERS = False


def _wrap_cvxpy(rec: Recorder) -> None:
    import cvxpy as cp

    prefer_open_solvers()
    original = cp.Problem.solve

    def solve(self, *args, **kwargs):
        try:
            return original(self, *args, **kwargs)
        finally:
            if rec.depth == 0:
                sol = {v.name(): rec.plain(v.value) for v in self.variables()}
                rec.record("cvxpy", self.status, self.value, sol, self.constraints)

    solve.__doc__ = original.__doc__
    cp.Problem.solve = solve


def _wrap_solve_problem(rec: Recorder, real):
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
        constraints = kwargs.get("constraints", args[0] if args else None)
        if claims_infeasible(None if status is None else str(status)):
            try:
                from m3pdsl.handbook.solve import _flatten

                constraints = _flatten(constraints)
            except Exception:
                constraints = None
        rec.record("solve_problem", status, cost, solution, constraints)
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


def run(config_path: str) -> int:
    import builtins
    import traceback

    t0 = time.monotonic()
    cfg = json.loads(Path(config_path).read_text())
    workdir = cfg["workdir"]
    reserve = bytearray(8 << 20)
    runner = os.getpid()
    install_guard(workdir, int(cfg.get("max_spawns", MAX_SPAWNS)))
    report: dict[str, Any] = {
        "version": 1,
        "error": None,
        "memory": False,
        "solves": [],
        "call_log": [],
    }
    rec = Recorder(workdir, t0 + 0.75 * float(cfg.get("time_limit", 60)))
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
    report["solves_made"] = rec.count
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
