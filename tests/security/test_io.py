"""What `m3p` reads and writes: only regular files, at most a size cap, never blocking; one JSON
record per input; output paths refused before the work; every file it writes replaced
atomically (killed at any moment: the old content or the new one); the time limit honoured
while a mission is lowered."""

from __future__ import annotations

import json
import os
import random
import re
import resource
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "uav_two_boxes.m3p"
BAD = "workspace [-3, 3] x [-3, 3]\nagent d : uav { start (0, 0) goal (1, 1) segmnts 4 }\n"


def m3p(*args, cwd=None, stdin=None, timeout=60, limits=None):
    """`python -m m3pdsl ...` in a subprocess (memory capped at 3 GB, so a reader that does not
    stop fails fast instead of filling the machine); `limits`: more rlimits to set."""

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
        for which, value in (limits or {}).items():
            resource.setrlimit(which, (value, value))

    return subprocess.run(
        [sys.executable, "-m", "m3pdsl", *map(str, args)],
        cwd=cwd or ROOT,
        stdin=stdin,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=cap,
        env=os.environ | {"PYTHONPATH": str(ROOT)},
    )


def one_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# reading ------------------------------------------------------------------------------------


def test_check_dev_zero_is_refused_at_once():
    t0 = time.monotonic()
    proc = m3p("check", "/dev/zero", timeout=30)
    assert proc.returncode == 2
    assert one_line(proc.stderr) == "m3p: /dev/zero: not a regular file (a character device)"
    assert time.monotonic() - t0 < 20


def test_check_a_fifo_does_not_block(tmp_path):
    fifo = tmp_path / "m.m3p"
    os.mkfifo(fifo)
    proc = m3p("check", fifo, timeout=30)  # the old reader waited forever for a writer
    assert proc.returncode == 2
    assert one_line(proc.stderr) == f"m3p: {fifo}: not a regular file (a FIFO)"


def test_fmt_goes_on_past_a_file_it_cannot_read(tmp_path):
    fifo = tmp_path / "f.m3p"
    os.mkfifo(fifo)
    proc = m3p("fmt", fifo, EXAMPLE, timeout=30)
    assert proc.returncode == 2  # a usage error wins over the formatted file's 0
    assert one_line(proc.stderr) == f"m3p: {fifo}: not a regular file (a FIFO)"
    assert proc.stdout.startswith(EXAMPLE.read_text().splitlines()[0])


def test_folders_and_sockets_are_not_missions(tmp_path):
    proc = m3p("check", tmp_path)
    assert proc.returncode == 2
    assert one_line(proc.stderr) == f"m3p: {tmp_path}: not a regular file (a folder)"
    path = tmp_path / "s.m3p"
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(path))
        proc = m3p("fmt", path)
    assert proc.returncode == 2
    assert one_line(proc.stderr) == f"m3p: {path}: not a regular file (a socket)"


def test_a_mission_over_the_size_cap_is_refused_unread(tmp_path):
    big = tmp_path / "big.m3p"
    with big.open("wb") as f:
        f.truncate(17 << 20)  # sparse: 17 MiB of NULs
    proc = m3p("check", big)
    assert proc.returncode == 2
    assert one_line(proc.stderr) == f"m3p: {big}: the mission is 17 MiB, over the 16 MiB limit"
    with open("/dev/zero", "rb") as zero:  # stdin is read up to the cap, no further
        proc = m3p("check", "-", stdin=zero)
    assert proc.returncode == 2
    assert "<stdin>: the mission is over the 16 MiB limit" in one_line(proc.stderr)


def test_check_json_has_one_record_per_input_whatever_fails(tmp_path):
    good, bad, fifo = tmp_path / "good.m3p", tmp_path / "bad.m3p", tmp_path / "fifo.m3p"
    good.write_text(EXAMPLE.read_text())
    bad.write_text(BAD)
    os.mkfifo(fifo)
    missing = tmp_path / "missing.m3p"
    proc = m3p("check", "--format", "json", good, bad, missing, fifo, good)
    assert proc.returncode == 2  # a file could not be read: that outranks a mission's errors
    report = json.loads(proc.stdout)
    assert [r["file"] for r in report] == [str(p) for p in (good, bad, missing, fifo, good)]
    assert [r["ok"] for r in report] == [True, False, False, False, True]
    assert report[0]["error"] is None and report[0]["diagnostics"] == []
    assert report[1]["error"] is None and report[1]["diagnostics"][0]["code"] == "E203"
    assert "cannot read" in report[2]["error"] and "No such file" in report[2]["error"]
    assert report[3]["error"] == f"{fifo}: not a regular file (a FIFO)"
    assert proc.stderr == ""
    # the text form goes on past an unreadable file too
    proc = m3p("check", missing, good)
    assert proc.returncode == 2
    assert f"{good}: ok" in proc.stdout and f"m3p: cannot read {missing}" in proc.stderr


def test_results_and_bench_files_are_read_as_regular_files(tmp_path):
    fifo = tmp_path / "results.json"
    os.mkfifo(fifo)
    proc = m3p("compare", fifo, fifo, timeout=30)
    assert proc.returncode == 2
    assert one_line(proc.stderr) == f"m3p: {fifo}: not a regular file (a FIFO)"
    bench = tmp_path / "bench"
    bench.mkdir()
    os.mkfifo(bench / "eval.jsonl")
    proc = m3p("bench", "oracle", bench, "--split", "eval", "--workers", "1", timeout=30)
    assert proc.returncode == 2
    assert one_line(proc.stderr).endswith("eval.jsonl: not a regular file (a FIFO)")
    (bench / "eval.jsonl").unlink()
    (bench / "eval.jsonl").write_text('{"id": "a"}\n[1, 2]\n')
    proc = m3p("bench", "oracle", bench, "--split", "eval", "--workers", "1")
    assert proc.returncode == 2
    assert one_line(proc.stderr).endswith("eval.jsonl: line 2 is not a sample (no `id`)")


# output paths, checked before the work -------------------------------------------------------


@pytest.mark.parametrize(
    "args, message",
    [
        (["--json", "{tmp}"], "m3p: {tmp}: is a folder, give a file name for the JSON result"),
        (["--json", "{tmp}/no/r.json"], "m3p: {tmp}/no/r.json: no folder {tmp}/no"),
        (["--plot", "{tmp}/p.xyz"], "m3p: {tmp}/p.xyz: `.xyz`; the picture is written as "),
        (["--plot", "{tmp}/p"], "m3p: {tmp}/p: no extension; the picture is written as "),
        (["--plot", "-"], "m3p: -: the picture needs a file name here"),
    ],
)
def test_solve_refuses_an_output_it_cannot_write_before_solving(tmp_path, args, message):
    args = [a.format(tmp=tmp_path) for a in args]
    t0 = time.monotonic()
    proc = m3p("solve", EXAMPLE, "--time-limit", "30", *args)
    assert proc.returncode == 2
    assert one_line(proc.stderr).startswith(message.format(tmp=tmp_path))
    assert proc.stdout == ""  # nothing was solved
    assert time.monotonic() - t0 < 25


def test_other_outputs_are_checked_before_the_work(tmp_path):
    afile = tmp_path / "file"
    afile.write_text("x")
    proc = m3p("export", EXAMPLE, tmp_path / "no" / "m.lp")
    assert proc.returncode == 2 and one_line(proc.stderr).endswith(f"no folder {tmp_path}/no")
    proc = m3p("bench", "generate", "--out", afile, "--limit", "1")
    assert proc.returncode == 2 and one_line(proc.stderr) == f"m3p: {afile}: not a folder"
    proc = m3p("bench", "generate", "--out", afile / "sub", "--limit", "1")
    assert (
        proc.returncode == 2
        and one_line(proc.stderr) == f"m3p: {afile}/sub: {afile} is not a folder"
    )
    bench = tmp_path / "bench"
    bench.mkdir()
    proc = m3p("eval", "--model", "oracle", "--bench", bench, "--out", afile)
    assert proc.returncode == 2 and one_line(proc.stderr) == f"m3p: {afile}: not a folder"
    proc = m3p("bench", "oracle", bench, "--json", tmp_path / "no" / "r.json")
    assert proc.returncode == 2 and "no folder" in one_line(proc.stderr)
    proc = m3p("schema", "--out", tmp_path)
    assert proc.returncode == 2 and "is a folder" in one_line(proc.stderr)


@pytest.mark.slow
def test_solve_json_dash_is_stdout_and_devices_are_written_through(tmp_path):
    proc = m3p("solve", EXAMPLE, "--time-limit", "20", "--json", "-", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["status"] in ("optimal", "feasible")
    assert "verified: all checks passed" in proc.stderr  # the account, off stdout
    assert not (tmp_path / "-").exists()
    proc = m3p("solve", EXAMPLE, "--time-limit", "20", "--json", "/dev/null")
    assert proc.returncode == 0, proc.stderr
    assert Path("/dev/null").is_char_device()


# atomic writes ------------------------------------------------------------------------------


def _obstacle_mission(n: int) -> str:
    """A messily formatted mission with `n` obstacles: a file whose rewrite takes a while."""
    lines = ["workspace [0,100]x[0,100]"]
    for i in range(n):
        x, y = 1 + (i % 45) * 2.2, 1 + (i // 45) * 2.2
        lines.append(f"obstacle o{i}=box ({x:.1f},{y:.1f})..({x + 1:.1f},{y + 1:.1f})   # {i}")
    lines.append("agent d:uav{start (0.5,0.5) goal(99.5,99.5)}")
    return "\n".join(lines) + "\n"


def _kill_when_changed(proc: subprocess.Popen, path: Path, before: os.stat_result) -> None:
    """SIGKILL `proc` the moment `path` first differs from `before` (or when it ends)."""
    while proc.poll() is None:
        try:
            st = os.stat(path)
        except FileNotFoundError:
            st = None
        if st is None or (st.st_ino, st.st_size, st.st_mtime_ns) != (
            before.st_ino,
            before.st_size,
            before.st_mtime_ns,
        ):
            proc.kill()
            break
    proc.wait()


@pytest.mark.slow
def test_fmt_in_place_killed_at_any_moment_leaves_old_or_new(tmp_path):
    old = _obstacle_mission(800)
    target = tmp_path / "m.m3p"
    target.write_text(old)
    new = m3p("fmt", target).stdout
    assert new and new != old
    rng = random.Random(4)
    t0 = time.monotonic()
    assert m3p("fmt", "--check", target).returncode == 1
    full = time.monotonic() - t0
    seen = set()
    for trial in range(12):
        target.write_text(old)
        before = os.stat(target)
        proc = subprocess.Popen(
            [sys.executable, "-m", "m3pdsl", "fmt", "-i", str(target)],
            cwd=ROOT,
            stderr=subprocess.DEVNULL,
        )
        if trial % 2:  # at a random moment of the run
            time.sleep(rng.uniform(0.3, 1.2) * full)
            proc.kill()
            proc.wait()
        else:  # the moment the target changes: mid-write, for a writer that is not atomic
            _kill_when_changed(proc, target, before)
        got = target.read_text()
        assert got in (old, new), f"trial {trial}: a torn file of {len(got)} characters"
        seen.add(got == new)
    assert seen == {True, False} or seen == {True}
    os.chmod(target, 0o640)
    assert m3p("fmt", "-i", target).returncode == 0
    assert stat_mode(target) == 0o640  # the rewrite keeps the file's mode


def stat_mode(path: Path) -> int:
    return os.stat(path).st_mode & 0o777


def test_fmt_in_place_that_cannot_finish_leaves_the_old_file(tmp_path):
    """A write cut off half way (here by the file size limit; a full disk is the same)."""
    old = _obstacle_mission(300)
    target = tmp_path / "m.m3p"
    target.write_text(old)
    proc = m3p("fmt", "-i", target, limits={resource.RLIMIT_FSIZE: len(old) // 2})
    assert proc.returncode == 2
    assert one_line(proc.stderr) == f"m3p: cannot write {target}: File too large"
    assert target.read_text() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.m3p"]  # no temporary left
    # without the limit: the rewrite goes through a symlink to the file, keeping the link
    link = tmp_path / "link.m3p"
    link.symlink_to(target)
    assert m3p("fmt", "-i", link).returncode == 0
    assert link.is_symlink() and target.read_text().startswith("workspace [0, 100] x [0, 100]")


def test_solve_json_that_cannot_finish_leaves_the_old_file(tmp_path):
    out = tmp_path / "r.json"
    out.write_text('{"old": true}\n')
    proc = m3p(
        "solve", EXAMPLE, "--time-limit", "20", "--json", out,
        limits={resource.RLIMIT_FSIZE: 64},
    )  # fmt: skip
    assert proc.returncode == 2
    assert one_line(proc.stderr) == f"m3p: cannot write {out}: File too large"
    assert json.loads(out.read_text()) == {"old": True}


@pytest.mark.slow
def test_bench_generate_killed_at_random_moments_leaves_whole_files(tmp_path):
    out = tmp_path / "bench"
    args = ["bench", "generate", "--out", str(out), "--families", "footstep", "--splits"]
    args += ["eval", "--workers", "1"]
    first = m3p(*args, "--limit", "1")
    assert first.returncode == 0, first.stderr
    old = {p.name: p.read_text() for p in out.iterdir()}
    rng = random.Random(7)
    for trial in range(6):
        before = os.stat(out / "eval.jsonl")
        proc = subprocess.Popen(
            [sys.executable, "-m", "m3pdsl", *args, "--limit", str(2 + trial % 3)],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        if trial % 2:
            time.sleep(rng.uniform(1.0, 6.0))
            proc.kill()
            proc.wait()
        else:  # the moment the split file changes: mid-write, for a writer that is not atomic
            _kill_when_changed(proc, out / "eval.jsonl", before)
        for name in ("eval.jsonl", "manifest.json"):
            text = (out / name).read_text()
            assert text == old[name] or text.endswith("\n"), f"trial {trial}: {name} torn"
            if name.endswith(".jsonl"):
                ids = [json.loads(line)["id"] for line in text.splitlines()]
                assert ids and ids[0] == json.loads(old[name].splitlines()[0])["id"], ids
            else:
                json.loads(text)
        old = {p.name: p.read_text() for p in out.iterdir() if not p.name.startswith(".")}
    done = m3p(*args, "--limit", "4")
    assert done.returncode == 0, done.stderr
    rows = [json.loads(line) for line in (out / "eval.jsonl").read_text().splitlines()]
    assert len(rows) == 4
    progress = (out / "progress.jsonl").read_text().splitlines()
    assert all(json.loads(line) for line in progress)  # no torn row left in the middle


# the time limit while lowering ------------------------------------------------------------


@pytest.mark.slow
def test_solve_honours_the_time_limit_while_lowering(tmp_path):
    """120 boxes in 3D: the region cover alone takes longer than the limit and its grace (it
    ran to a verified plan at 12 s under `--time-limit 1`)."""
    rng = random.Random(2)
    lines = ["workspace [0, 20] x [0, 20] x [0, 20]"]
    for i in range(120):
        x, y, z = (rng.uniform(2, 16) for _ in range(3))
        s = rng.uniform(0.1, 0.6)
        lines.append(
            f"obstacle o{i} = box ({x:.3f}, {y:.3f}, {z:.3f}) .. "
            f"({x + s:.3f}, {y + s:.3f}, {z + s:.3f})"
        )
    lines.append("agent d : uav { start (0.5, 0.5, 0.5) goal (19.5, 19.5, 19.5) }")
    mission = tmp_path / "many.m3p"
    mission.write_text("\n".join(lines) + "\n")
    out = tmp_path / "r.json"
    proc = m3p("solve", mission, "--time-limit", "1", "--json", out, timeout=120)
    assert proc.returncode == 4, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    result = json.loads(out.read_text())
    assert result["status"] == "time_limit"
    # stopped by the pipeline's own deadline, or else by the CLI's backstop past the grace
    assert sum(result["times_s"].values()) < 1 + 5 + 1.5, result["times_s"]
    said = re.search(r"the time limit \(1 s\) ran out while (.*): stopped at", proc.stdout)
    if said:
        assert said.group(1).startswith("compiling the mission")
