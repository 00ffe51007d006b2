"""Run an untrusted Python program in the paper's format in a separate, confined, limited process.

A language model trained in the paper's style writes a Python program that calls the handbook's
functions (`m3pdsl.handbook`, the 23 discretization functions plus `solve_problem`) and CVXPY.
`run_program` runs such a program and returns what it did as plain data; given the mission the
program was written for, it also checks the program's plan against the mission (`m3pdsl.verify`).

Four processes take part:

- the *parent* (`run_program`, :mod:`.parent`) makes a fresh run directory, starts the janitor
  and then the supervisor in a new session, hands the supervisor a random token on a pipe it
  keeps open, reads back and checks what comes out, kills the supervisor's process group in any
  case and deletes the directory;
- the *janitor* (:mod:`.janitor`, a standard-library script in a session of its own) waits on
  a pipe from the parent; when it closes (the parent finished, or was killed, even by SIGKILL)
  it kills the supervisor's group and every process of the run's own user, and removes the run
  directory: nothing of a run outlives its parent by more than about a second;
- the *supervisor* (trusted: :mod:`.supervisor`, inside bubblewrap in the default mode) marks
  itself a child subreaper and not dumpable, starts the runner confined and limited, polls it,
  and kills every descendant when the runner ends, runs out of time, goes over a limit, or when
  the pipe from the parent closes; its report goes to the parent on its stdout with the token
  (a program cannot forge it: it never sees the token and cannot read the supervisor's memory);
- the *runner* (:mod:`.child`) installs a guard (an audit hook), makes the handbook's names,
  `np` and `cp` available where the program uses them (the paper's programs call the API
  without importing it), makes CVXPY's default solver choice skip commercial solvers (drake
  brings MOSEK, unlicensed; Gurobi's pip licence is size-limited: a plain `Problem.solve()`
  takes HiGHS for a MILP, SCIP for an MIQP, Clarabel or OSQP otherwise), records every
  `solve_problem` call and every `cvxpy.Problem.solve`, executes the program, and writes a JSON
  report into the working directory: the error (type, message, the program's line), the
  solves, the handbook session's run log; for each solve that claims infeasibility, its
  constraints as a linear model (CVXPY's canonical form) in a file of its own.

Limits on the program (both modes): RLIMIT_AS (memory per process), RLIMIT_CPU (time limit +
1 s), RLIMIT_FSIZE (64 MiB per file), RLIMIT_NOFILE (1024), RLIMIT_CORE (0), and the wall-clock
limit. Processes and threads: RLIMIT_NPROC holds the program to `MAX_TASKS` (256) tasks, threads
included, whenever it runs as a user other than root (its own user when the parent is root;
the parent's user + 256 otherwise); the supervisor also polls every 0.1 s and kills everything
at more than `MAX_PROCESSES` (64) live processes or `MAX_TASKS` threads (the only bound on a
program left running as root), and the guard refuses more than `MAX_SPAWNS` (256) Python-level
forks and spawns in all. Disk: the working directory, and under bubblewrap its /tmp and
/dev/shm (folders of the run directory on disk, not memory), are measured every 0.25 s and
everything is killed beyond `DISK_LIMIT` (256 MiB) or `DISK_ENTRIES_LIMIT` (10,000 files).
Not limited: CPU share; the memory of all processes together (RLIMIT_AS is per process, so up
to 64 x the limit); the polls' overshoot between two polls.

What holds in each mode (`result["isolation"]`; `result["walls"]` says what held in the run):

- ``"bwrap"``, the default (bubblewrap installed and able to confine a Python here, probed once
  per process; otherwise `run_program` refuses with :class:`IsolationUnavailable`): the
  sandbox's file system is a fresh root holding only, read-only, the interpreter (its
  executable, standard library, libpython), the virtual environment, this package, the
  system's shared-library folders, /etc/ld.so.cache and /sys/devices/system/cpu (and, when it
  has a user of its own, an /etc/passwd and /etc/group naming only root and it); read-write only
  its working directory, its /tmp and /dev/shm (on disk, measured); a fresh /dev and a /proc of
  its own PID namespace. Nothing else of the host: no /var, /home, /root, /srv, /opt, /run
  (no host unix socket is reachable), no host /tmp, no /bin, /usr/bin or shell. Namespaces:
  PID (it sees and signals only its own processes; the kernel kills all of them when the
  supervisor goes), network (a loopback of its own: no route out, no host service), IPC, UTS,
  cgroup. When the parent is root the program runs as a fresh user and group of its own
  (`isolation.sandbox_ids`), with no capabilities and no_new_privs; otherwise as the parent's
  user, with no capabilities. A seccomp filter (x86_64) refuses new namespaces (no private
  tmpfs through a user namespace), mounts, ptrace, process_vm_*, keyrings, BPF,
  perf_event_open, userfaultfd, io_uring, memfd_create, SysV shared memory, module loading,
  kexec and all x32 and 32-bit calls (`isolation.SECCOMP_DENIED_X86_64`); elsewhere than
  x86_64 there is no filter (`walls["seccomp"]` is False).
- ``"rlimits"`` (only when asked for; `result["guarantees"]` and `format_result` say it is
  weaker): no mount or PID namespace. Landlock, where the kernel has it (`walls["landlock"]`
  is its ABI, 0 where there is none): reads and execution only of the paths bubblewrap would
  bind, plus /proc and the config; writes only in the working directory; from ABI 4 no TCP
  bind or connect; from ABI 6 no signals and no abstract unix sockets outside the sandbox. The
  same limits, seccomp filter and cleanup; the runner is also not allowed to ptrace or read the
  memory of processes outside (Landlock), and when the parent is root it runs in a network
  namespace of its own (`result["network"]` "namespace") and as a fresh user where that user
  can reach the interpreter through the host's folders (else as root without capabilities).
  Not held in this mode: the program sees the host's processes in /proc (command lines, not
  environments), can connect to host unix sockets by path where their permissions allow, and,
  without Landlock, reads and writes whatever its user may (a .pth in site-packages, as root),
  including the host's /tmp and /dev/shm, which no disk limit measures. With Landlock it has
  no /tmp or /dev/shm of its own (TMPDIR is its working directory; POSIX semaphores, hence
  multiprocessing's locks, are refused).

The guard is installed in both modes, so a program sees the same refusals in either: writes
outside the working directory (open for writing, os.open with or without a dir_fd, rename,
remove, mkdir, chmod, ...: `PermissionError`), network sockets (anything but AF_UNIX) and name
lookups, shell command lines (`os.system`, `os.popen`, `subprocess` with `shell=True`, any
shell executable) and more than `MAX_SPAWNS` processes. These are guards against accidents, not
walls: native code (ctypes, a C extension) and child processes are not guarded; the walls are
the mode's above. Only the runner writes the report (a forked child that ends, or fails, exits
without it). Environment: cwd, HOME and TMPDIR are the working directory; the environment is
otherwise rebuilt from scratch (PATH of the interpreter's folders, a PYTHONPATH that finds this
package, one thread per BLAS).

Never the program's word: the runner's report is written by code in the program's process, so
the parent validates its shape and sizes (`MAX_SOLVES`, `CALL_LOG_LIMIT`, `REPORT_LIMIT`)
before using it. A solve status that claims infeasibility counts only when the parent
re-establishes it: it re-solves the model recorded for that solve with HiGHS itself
(`parent.recheck_infeasible`, at most `MODEL_MAX_ROWS` rows, `MODEL_MAX_COLS` columns,
`MODEL_MAX_NONZEROS` nonzeros, `RESOLVE_TIME_LIMIT` seconds); otherwise `result["solve_status"]`
is ``"unverified"`` (`solve_claimed` keeps the claim, `solve_check` says why). A re-established
infeasibility is a fact about the recorded model only: that it is the sample's or the
mission's model is for the caller to establish (a forged record can only prove its own model
infeasible). Objectives and other statuses remain the program's claims; a plan's verdict comes
from the verifier, which checks the plan against the mission's geometry, after its size is
capped (`MAX_PLAN_RECORDS`, `MAX_RECORD_ITEMS`, `MAX_PLAN_ITEMS`: over them, not verified).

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

from m3pdsl.sandbox.child import PAPER_API
from m3pdsl.sandbox.isolation import bwrap_available
from m3pdsl.sandbox.limits import (
    CALL_LOG_LIMIT,
    CONFIG_FILE,
    DISK_ENTRIES_LIMIT,
    DISK_LIMIT,
    FILE_SIZE_LIMIT,
    ISOLATIONS,
    MAX_PLAN_ITEMS,
    MAX_PLAN_RECORDS,
    MAX_PROCESSES,
    MAX_RECORD_ITEMS,
    MAX_SOLVES,
    MAX_SPAWNS,
    MAX_TASKS,
    MODEL_MAX_COLS,
    MODEL_MAX_NONZEROS,
    MODEL_MAX_ROWS,
    OPEN_FILES_LIMIT,
    OUTPUT_LIMIT,
    PROGRAM_FILE,
    REPORT_FILE,
    REPORT_LIMIT,
    RESOLVE_TIME_LIMIT,
    SOLUTION_ELEMENTS,
    STARTUP_GRACE_S,
    STATUSES,
    STDERR_FILE,
    STDOUT_FILE,
)
from m3pdsl.sandbox.mapping import result_plan, verify_result
from m3pdsl.sandbox.parent import (
    RLIMITS_WARNING,
    IsolationUnavailable,
    format_result,
    recheck_infeasible,
    run_program,
)

__all__ = [
    "CALL_LOG_LIMIT",
    "CONFIG_FILE",
    "DISK_ENTRIES_LIMIT",
    "DISK_LIMIT",
    "FILE_SIZE_LIMIT",
    "ISOLATIONS",
    "MAX_PLAN_ITEMS",
    "MAX_PLAN_RECORDS",
    "MAX_PROCESSES",
    "MAX_RECORD_ITEMS",
    "MAX_SOLVES",
    "MAX_SPAWNS",
    "MAX_TASKS",
    "MODEL_MAX_COLS",
    "MODEL_MAX_NONZEROS",
    "MODEL_MAX_ROWS",
    "OPEN_FILES_LIMIT",
    "OUTPUT_LIMIT",
    "PAPER_API",
    "PROGRAM_FILE",
    "REPORT_FILE",
    "REPORT_LIMIT",
    "RESOLVE_TIME_LIMIT",
    "RLIMITS_WARNING",
    "SOLUTION_ELEMENTS",
    "STARTUP_GRACE_S",
    "STATUSES",
    "STDERR_FILE",
    "STDOUT_FILE",
    "IsolationUnavailable",
    "bwrap_available",
    "format_result",
    "recheck_infeasible",
    "result_plan",
    "run_program",
    "verify_result",
]
