"""The janitor of one sandbox run: when the parent goes away (done, or killed even by SIGKILL),
it kills what is left of the run and removes the run's directory.

`run_program` starts it first, as ``python -I -S janitor.py BASE UID`` in a session of its own
(standard library only: it must start fast and import nothing of the project), and keeps the
write end of its stdin. The parent writes ``pgid N`` once the supervisor is started; when that
pipe closes, the janitor waits a moment for the supervisor (which watches its own pipe from the
parent and kills everything it started), then kills the supervisor's process group, kills every
process of the run's own user (UID, when the run has one: ``kill(-1)`` as that user reaches
exactly the program's processes, wherever they moved), and removes BASE.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sys
import time


def _kill_user(uid: int) -> None:
    pid = os.fork()
    if pid == 0:
        try:
            os.setgroups([])
            os.setresgid(uid, uid, uid)
            os.setresuid(uid, uid, uid)
            os.kill(-1, signal.SIGKILL)
        except OSError:
            pass
        os._exit(0)
    os.waitpid(pid, 0)


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def main(argv: list[str]) -> int:
    base, uid = argv[0], int(argv[1])
    pgid = None
    buf = b""
    while True:
        try:
            chunk = os.read(0, 256)
        except OSError:
            chunk = b""
        if not chunk:
            break
        buf += chunk
        *lines, buf = buf.split(b"\n")
        for line in lines:
            if line.startswith(b"pgid ") and line[5:].strip().isdigit():
                pgid = int(line[5:])
    if pgid is not None:
        deadline = time.monotonic() + 1.0
        while _group_alive(pgid) and time.monotonic() < deadline:
            time.sleep(0.02)
        with contextlib.suppress(OSError):
            os.killpg(pgid, signal.SIGKILL)
    for _ in range(50):
        if uid >= 0 and os.geteuid() == 0:
            _kill_user(uid)
        shutil.rmtree(base, ignore_errors=True)
        if not os.path.lexists(base):
            break
        time.sleep(0.1)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
