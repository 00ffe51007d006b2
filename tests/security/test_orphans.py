"""No process outlives a killed `m3p bench generate --workers 2`: its pool workers and
multiprocessing's resource tracker go with it (SIGKILL of the parent, as the kernel's OOM
killer or a CI timeout would send)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _session(sid: int) -> dict[int, str]:
    """The processes of session `sid`: {pid: command line}."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        fields = stat.rpartition(")")[2].split()
        if fields[0] != "Z" and int(fields[3]) == sid:
            out[int(entry)] = cmd
    return out


def _wait_for(pred, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


@pytest.mark.parametrize("moment", ["workers starting", "workers solving"])
def test_bench_generate_killed_leaves_no_process(tmp_path, moment):
    # families whose samples take seconds each: the workers are mid-solve when the parent dies
    # (a worker between tasks notices a dead parent by itself; one mid-solve did not)
    cmd = [sys.executable, "-m", "m3pdsl", "bench", "generate", "--workers", "2"]
    cmd += ["--limit", "4", "--families", "uav+ik+grasp,multi-uav", "--splits", "eval"]
    cmd += ["--out", str(tmp_path / "bench")]
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=os.environ | {"TMPDIR": str(tmp)},
    )
    sid = proc.pid
    try:

        def workers() -> list[int]:
            return [p for p, c in _session(sid).items() if "spawn_main" in c]

        assert _wait_for(lambda: len(workers()) == 2, 60), _session(sid)
        if moment == "workers solving":
            time.sleep(3.0)  # past the workers' imports: each is inside a sample's solve
        assert proc.poll() is None, "the run ended before it was killed: give it more work"
        before = _session(sid)
        assert any("resource_tracker" in c for c in before.values()), before
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        gone = _wait_for(lambda: not _session(sid), 10 if moment == "workers starting" else 3)
        assert gone, f"left behind: {_session(sid)}"
        assert not list(tmp.iterdir()), "temporary files left behind"
    finally:
        proc.kill()
        proc.wait()
        for pid in _session(sid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def _nap(seconds: float) -> dict:
    time.sleep(seconds)
    return {"slept": seconds}


def _children() -> list[int]:
    me = str(os.getpid())
    out = []
    for entry in os.listdir("/proc"):
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rpartition(")")[2].split()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
        except (OSError, ValueError):
            continue
        if fields[1] == me and fields[0] != "Z" and b"spawn_main" in cmd:
            out.append(int(entry))
    return out


def test_an_interrupted_map_kills_its_workers_without_waiting():
    from m3pdsl.bench.parallel import map_unordered

    results = map_unordered(_nap, [0.0, 60.0, 60.0, 60.0], 2, False, "naps")
    assert next(results) == {"slept": 0.0}
    assert len(_children()) == 2
    t0 = time.monotonic()
    results.close()  # the consumer stops: the pool must not wait for the 60 s naps
    assert time.monotonic() - t0 < 10
    assert _wait_for(lambda: not _children(), 5), _children()
