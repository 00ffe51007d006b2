"""The sandbox's limits and file names, in one place (the parent, the supervisor and the runner
read them from here)."""

from __future__ import annotations

STATUSES = ("ok", "error", "timeout", "memory", "killed")
ISOLATIONS = ("bwrap", "rlimits")

PROGRAM_FILE = "program.py"
REPORT_FILE = "report.json"
STDOUT_FILE = "stdout.txt"
STDERR_FILE = "stderr.txt"
CONFIG_FILE = "sandbox.json"
MODEL_FILE = "model-{id}.json"  # the runner's record of a solve that claims infeasibility

# what the parent reads back
OUTPUT_LIMIT = 64 * 1024  # bytes of each of stdout and stderr kept (head and tail)
REPORT_LIMIT = 32 * 1024 * 1024  # bytes of the runner's report the parent reads at most
MODEL_LIMIT = 32 * 1024 * 1024  # bytes of a recorded model the parent reads at most
SOLUTION_ELEMENTS = 1_000_000  # numbers the runner keeps across all solutions
CALL_LOG_LIMIT = 10_000  # entries of the call log kept
MAX_SOLVES = 256  # solves a report holds (the runner keeps the last ones)
# values (counted by their commas, before parsing) a report or a model may hold: what the
# runner writes at most, and a bound on the parent's memory and time for a forged one
REPORT_MAX_VALUES = 2 * SOLUTION_ELEMENTS + 4 * CALL_LOG_LIMIT + 100_000

# what the parent re-solves (a recorded model over these is not re-solved: unverified)
MODEL_MAX_COLS = 100_000
MODEL_MAX_ROWS = 100_000
MODEL_MAX_NONZEROS = 500_000
MODEL_MAX_VALUES = 2 * MODEL_MAX_NONZEROS + 2 * MODEL_MAX_ROWS + 4 * MODEL_MAX_COLS + 1_000
RESOLVE_TIME_LIMIT = 20.0  # seconds HiGHS gets in the parent to re-establish an infeasibility

# what the verifier is given at most (a plan over these is not built: not verified)
MAX_PLAN_RECORDS = 64  # robots' records (UAV paths, chains, feet, contact sets) found
MAX_RECORD_ITEMS = 2_000  # segments of one UAV path, steps of one biped, contacts, pivots
MAX_PLAN_ITEMS = 20_000  # all of them together

# what the program may use
FILE_SIZE_LIMIT = 64 * 1024 * 1024  # RLIMIT_FSIZE: bytes of one file
DISK_LIMIT = 256 * 1024 * 1024  # bytes of the working directory, /tmp and /dev/shm together
DISK_ENTRIES_LIMIT = 10_000  # files and directories there
OPEN_FILES_LIMIT = 1024
MAX_PROCESSES = 64  # live processes (the supervisor's poll)
MAX_TASKS = 256  # threads of all its processes (RLIMIT_NPROC of its own user; the poll too)
MAX_SPAWNS = 4 * MAX_PROCESSES  # processes the program may start in all (the guard's count)
STARTUP_GRACE_S = 20.0  # the parent's margin over the time limit before it kills the supervisor
POLL_S = 0.05  # the supervisor's loop
DISK_POLL_S = 0.25  # how often it measures the disk
