"""The executors on a real Ray cluster on this machine (issue 27).

A module fixture starts a local Ray head (2 CPUs, its own fresh temp dir) and stops it after,
checking that no process of it is left. On that cluster: a small bench generated on Ray is byte
for byte the local one; tasks that loop, crash or allocate without end each cost only their own
task (timeout, crashed, memory) while the others give their results, in the order asked by
index; real answers (the sample's own, and Python answers that loop, crash and allocate in the
sandbox) score as locally; the actors and their pool workers are gone once the executor closes.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
ray_cloudpickle = pytest.importorskip("ray.cloudpickle")

from m3pdsl.bench.generate import generate_bench  # noqa: E402
from m3pdsl.bench.oracle import load_samples  # noqa: E402
from m3pdsl.bench.parallel import using  # noqa: E402
from m3pdsl.executors import LocalExecutor, RayExecutor, make_executor  # noqa: E402
from m3pdsl.lm import score_many, target  # noqa: E402

FAST_FAMILIES = ("footstep", "finger-selection", "footstep+ik", "multi-ik")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[-1].split()[0] != "Z"
    except OSError:
        return False


def _procs_mentioning(text: str) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit() or int(d) == os.getpid():
            continue
        try:
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read().decode(errors="replace")
        except OSError:
            continue
        if text in cmd and _alive(int(d)):
            out.append(int(d))
    return out


@pytest.fixture(scope="module")
def cluster():
    """A local Ray head on 127.0.0.1 with a fresh short temp dir; after the module, no process
    of it (raylet, GCS, workers: each names the temp dir or the session) is left."""
    tmp = tempfile.mkdtemp(prefix="r", dir="/tmp")
    ctx = ray.init(
        num_cpus=2,
        include_dashboard=False,
        _temp_dir=tmp,
        log_to_driver=False,
        _node_ip_address="127.0.0.1",
    )
    # this module's task functions go to the workers by value (the test folder is not on
    # their path)
    ray_cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ctx
    ray.shutdown()
    deadline = time.monotonic() + 20
    while _procs_mentioning(tmp) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = _procs_mentioning(tmp)
    shutil.rmtree(tmp, ignore_errors=True)
    assert not left, f"Ray processes left after shutdown: {left}"


# tasks that misbehave: each must cost its own task only ------------------------------------


def double(x: int) -> int:
    return 2 * x


def loop(_: int) -> None:
    while True:
        pass


def crash(_: int) -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def grow(_: int) -> None:
    chunks = []
    while True:
        chunks.append(bytearray(64 << 20))


def test_make_executor_names_the_two():
    ex = make_executor("local", 1, 5.0)
    assert isinstance(ex, LocalExecutor)
    ex.close()
    with pytest.raises(ValueError, match="--address"):
        make_executor("local", 1, 5.0, address="127.0.0.1:6379")
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("dask", 1, 5.0)


def test_an_unreachable_cluster_is_a_usage_error_at_once(capsys, tmp_path):
    """Ray's own `init` waits on an address nobody answers without end."""
    from m3pdsl.cli import main

    t0 = time.monotonic()
    code = main(["bench", "oracle", str(tmp_path), "--executor", "ray", "--address", "127.0.0.1:1"])
    assert code == 2 and time.monotonic() - t0 < 30
    assert "no Ray cluster answers at 127.0.0.1:1" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["local", "ray"])
def test_a_loop_a_crash_and_an_allocation_cost_only_their_task(cluster, kind):
    fns = [double, loop, double, crash, double, grow, double]
    tasks = [(fn, i) for i, fn in enumerate(fns)]
    with make_executor(kind, 2, timeout=4.0, memory=512 << 20) as ex:
        got = {idx: (outcome, value) for idx, outcome, value in ex.imap(_call, tasks)}
        # the same executor goes on after every failure
        again = sorted(ex.imap(double, [(i,) for i in range(4)]))
    assert sorted(got) == list(range(len(fns)))
    for i, fn in enumerate(fns):
        outcome, value = got[i]
        if fn is double:
            assert (outcome, value) == ("ok", 2 * i), got[i]
    assert got[1][0] == "timeout", got[1]
    assert got[3][0] == "crashed", got[3]
    assert got[5][0] == "memory", got[5]
    assert again == [(i, "ok", 2 * i) for i in range(4)]


def _call(fn, x):
    return fn(x)


@pytest.mark.slow
def test_the_actors_and_their_workers_are_gone_after_close(cluster):
    ex = RayExecutor(2, timeout=5.0)
    pids = ex.pids()
    assert len(pids) == 4 and all(_alive(p) for p in pids)
    assert sorted(ex.imap(double, [(i,) for i in range(3)])) == [(i, "ok", 2 * i) for i in range(3)]
    ex.close()
    deadline = time.monotonic() + 20
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [p for p in pids if _alive(p)]


# the real jobs ----------------------------------------------------------------------------------


def _bench(out: Path, ex) -> Path:
    with using(ex):
        generate_bench(
            out,
            0,
            workers=1 if ex is None else 2,
            limit=3,
            families=FAST_FAMILIES,
            splits=("grpo", "eval"),
            progress=False,
            log=lambda *_: None,
        )
    return out


@pytest.mark.slow
def test_a_bench_made_on_ray_is_the_local_one_byte_for_byte(cluster, small_bench, tmp_path):
    with RayExecutor(2, timeout=None) as ex:
        on_ray = _bench(tmp_path / "ray", ex)
    files = sorted(p.name for p in small_bench.glob("*.jsonl") if p.name != "progress.jsonl")
    assert files == ["eval.jsonl", "grpo.jsonl", "sft.jsonl"]
    for name in files:
        assert (on_ray / name).read_bytes() == (small_bench / name).read_bytes(), name


PY_LOOP = "while True:\n    pass\n"
PY_CRASH = "import os, signal\nos.kill(os.getpid(), signal.SIGKILL)\n"
PY_GROW = "chunks = []\nwhile True:\n    chunks.append(bytearray(64 << 20))\n"


def _answer(code: str) -> str:
    return f"<think>a plan</think><code>{code}</code>"


@pytest.mark.slow
def test_answers_score_on_ray_as_locally(cluster, small_bench):
    samples = load_samples(small_bench, "eval")[:2]
    a, b = samples
    jobs = [
        (a, target(a, "python")),
        (a, _answer(PY_LOOP)),
        (b, target(b, "python")),
        (b, _answer(PY_CRASH)),
        (a, _answer(PY_GROW)),
        (b, target(b, "python")),
    ]
    kw = dict(time_limit=5, timeout=20)
    with RayExecutor(2, timeout=20) as ex:
        on_ray = score_many(jobs, "python", pool=ex, **kw)
    local = score_many(jobs, "python", workers=2, **kw)
    assert [s["correct"] for s in on_ray] == [True, False, True, False, False, True], on_ray
    assert [s["correct"] for s in on_ray] == [s["correct"] for s in local]
    assert [s["failure"] for s in on_ray] == [s["failure"] for s in local]


@pytest.mark.slow
def test_the_cli_runs_the_oracle_on_a_running_cluster(cluster, small_bench):
    """`m3p bench oracle --executor ray --address HOST:PORT` from another process joins the
    running cluster (as a node of a real cluster would) and passes every sample."""
    address = cluster.address_info["gcs_address"]
    env = {**os.environ, "RAY_ADDRESS": ""}
    res = subprocess.run(
        [
            *(str(Path(sys.executable).parent / "m3p"), "bench", "oracle", str(small_bench)),
            *("--split", "eval", "--executor", "ray", "--address", address, "--workers", "2"),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
    )
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.slow
def test_the_grpo_reward_scorer_scores_on_ray_as_locally(cluster, small_bench):
    from training.rewards import RewardScorer

    samples = load_samples(small_bench, "eval")[:3]
    texts = [target(s, "dsl") for s in samples] + ["no answer at all"]
    batch = [*samples, samples[0]]
    got = {}
    for kind in ("ray", "local"):
        with RewardScorer("dsl", workers=2, time_limit=20, executor=kind) as scorer:
            got[kind] = [(s["correct"], s["failure"]) for s in scorer.score(batch, texts)]
    assert [c for c, _ in got["ray"]] == [True, True, True, False]
    assert got["ray"] == got["local"]
