"""The evaluation harness end to end: real solves, real (tiny, random) models, a real HTTP server.

The oracle's reference answers must score 100%; a tiny model with random weights must fail
every sample as "not executable" without stopping anything; the same model behind the loopback
OpenAI-compatible server must go through `OpenAIGenerator`, with the answer grammar honoured
(and an ignored grammar detected); an answer that loops is scored 0 while the run goes on; and
`m3p eval` writes its three files.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import pytest
from scored import scored

from m3pdsl.bench.oracle import load_samples
from m3pdsl.evaluate.generators import (
    Answer,
    Generator,
    GeneratorError,
    LocalModel,
    OpenAIGenerator,
    OracleGenerator,
    TransformersGenerator,
    drop_unknown_special,
)
from m3pdsl.evaluate.grammar import TAGS, answer_conforms, answer_grammar, code_parses
from m3pdsl.evaluate.harness import build_messages, evaluate
from m3pdsl.evaluate.metrics import compute_metrics, mean_over_runs
from m3pdsl.lm import KillablePool, parse_completion, target
from m3pdsl.lm.score import FAILURE_MODES

pytest.importorskip("transformers")
pytest.importorskip("llguidance")

MAX_NEW = 32


@pytest.fixture(scope="module")
def eval_samples(small_bench):
    return load_samples(small_bench, "eval")


@pytest.fixture(scope="module")
def pool():
    """One warm pool of scoring workers for the whole file (spawning one costs seconds)."""
    with KillablePool(2) as p:
        yield p


@pytest.fixture(scope="module")
def tiny_dir(small_bench, tmp_path_factory):
    from m3pdsl.lm.tiny import build_tiny

    return build_tiny(tmp_path_factory.mktemp("tiny"), load_samples(small_bench), vocab_size=1024)


@pytest.fixture(scope="module")
def tiny(tiny_dir):
    return LocalModel(tiny_dir)


@pytest.fixture(scope="module")
def server(tiny):
    from m3pdsl.evaluate.server import ChatApp, ChatServer

    with ChatServer(ChatApp(tiny, "tiny")) as srv:
        yield srv


class FixedGenerator(Generator):
    """Answers given in advance, in the order of the samples (answers a model could write)."""

    name = "fixed"

    def __init__(self, answers: list[str]):
        super().__init__(retries=0)
        self.answers = list(answers)

    def _complete(self, prompts, samples, seed):
        return [Answer(self.answers.pop(0), "stop") for _ in prompts]


# ---------------------------------------------------------------------------------------------
# (a) the oracle


@pytest.mark.parametrize("fmt", ["dsl", "python"])
def test_the_oracle_scores_full_marks(eval_samples, fmt, pool):
    res = evaluate(eval_samples, OracleGenerator(fmt), fmt, progress=False, pool=pool)
    assert len(res.records) == len(eval_samples)
    assert [r["id"] for r in res.records] == [s["id"] for s in eval_samples]
    bad = [
        (r["id"], r["error"], r.get("verdict_failures")) for r in res.records if not r["correct"]
    ]
    assert not bad
    m = res.metrics
    for group in (m["all"], m["single_modal"], m["multi_modal"], *m["per_family"].values()):
        assert group["sr"] == group["exec"] == group["api"] == group["format"] == 100.0
    assert m["all"]["traj_sr"] == m["all"]["sem_sr"] == 100.0
    assert m["all"]["collision_free"] in (100.0, None)
    assert m["failures"]["unsuccessful"] == 0
    assert set(m["failures"]["counts"]) == set(FAILURE_MODES)
    assert m["single_modal"]["average"] == "macro over families"
    assert res.config["format"] == fmt and res.config["split"] == "eval"
    assert all(
        r["answer"] == target(s, fmt) for r, s in zip(res.records, eval_samples, strict=True)
    )


def test_an_answer_scored_before_is_not_scored_again(eval_samples, pool):
    """Runs of a sampled evaluation share their scores: the same answer to the same sample is
    taken from `scores`, a new one is scored and added."""
    two = eval_samples[:2]
    scores: dict = {}
    first = evaluate(two, OracleGenerator("dsl"), "dsl", progress=False, pool=pool, scores=scores)
    assert set(scores) == {(s["id"], target(s, "dsl")) for s in two}
    again = evaluate(two, OracleGenerator("dsl"), "dsl", progress=False, pool=pool, scores=scores)
    # not solved again: the same scores, down to the time each scoring took
    assert [r["time_s"] for r in again.records] == [r["time_s"] for r in first.records]
    # ... and not counted as this call's scoring time
    assert first.metrics["time_s"]["reused"] == 0 and first.metrics["time_s"]["scoring_mean"] > 0
    assert again.metrics["time_s"]["reused"] == 2 and again.metrics["time_s"]["scoring_mean"] == 0
    assert [r["correct"] for r in again.records] == [True, True]
    other = evaluate(
        two, FixedGenerator(["mission", "mission"]), "dsl", progress=False, pool=pool, scores=scores
    )
    assert len(scores) == 4  # a new answer to each sample: scored, and kept
    assert [r["exec"] for r in other.records] == [False, False]


# ---------------------------------------------------------------------------------------------
# (b) a tiny local model


def test_a_tiny_random_model_fails_every_sample_without_stopping(eval_samples, tiny, pool):
    gen = TransformersGenerator(tiny, max_new_tokens=MAX_NEW, batch_size=2)
    res = evaluate(eval_samples, gen, "dsl", progress=False, pool=pool)
    assert [r["id"] for r in res.records] == [s["id"] for s in eval_samples]
    for r in res.records:
        assert isinstance(r["answer"], str)
        assert r["failure"] == "not executable" and not r["correct"] and not r["exec"]
        assert r["attempts"] == 2  # no think/code schema: asked once more
        assert r["finish_reason"] in ("stop", "length")
    m = res.metrics
    assert m["all"]["sr"] == m["all"]["exec"] == 0.0
    assert m["failures"]["counts"]["not executable"] == len(eval_samples)
    assert m["failures"]["shares"]["not executable"] == 100.0
    assert m["generation"]["retried"] == len(eval_samples)


def test_a_peft_adapter_folder_loads_on_its_base(tiny_dir, eval_samples, tmp_path):
    from peft import LoraConfig, get_peft_model
    from transformers import AutoModelForCausalLM

    base = AutoModelForCausalLM.from_pretrained(tiny_dir)
    cfg = LoraConfig(r=4, lora_alpha=8, target_modules=["q_proj", "v_proj"], task_type="CAUSAL_LM")
    peft_model = get_peft_model(base, cfg)  # B = 0 at init: the adapted model is the base
    peft_model.save_pretrained(tmp_path)
    saved = json.loads((tmp_path / "adapter_config.json").read_text())
    assert saved["base_model_name_or_path"] == str(tiny_dir)
    prompt = [build_messages(eval_samples[0], "dsl")]
    kw = {"max_new_tokens": 8, "retries": 0}
    adapted = TransformersGenerator(tmp_path, **kw)
    assert adapted.lm.base == str(tiny_dir)
    assert adapted.generate(prompt) == TransformersGenerator(tiny_dir, **kw).generate(prompt)


def test_a_local_model_decodes_under_the_grammar(tiny, eval_samples):
    gen = TransformersGenerator(tiny, grammar=True, max_new_tokens=12, retries=0)
    (answer,) = gen.complete([build_messages(eval_samples[0], "dsl")])
    assert answer.text.startswith("<think>") and answer.grammar_ignored is False
    assert "<think>" in gen._grammar_text and "| <think>" in gen._grammar_text  # as a token


def test_missing_or_unloadable_models_give_one_line_errors(tmp_path):
    with pytest.raises(GeneratorError, match="no such folder"):
        LocalModel(tmp_path / "nope")
    with pytest.raises(GeneratorError, match=r"no config\.json"):
        LocalModel(tmp_path)
    (tmp_path / "adapter_config.json").write_text(
        json.dumps({"base_model_name_or_path": str(tmp_path / "gone"), "peft_type": "LORA"})
    )
    with pytest.raises(GeneratorError, match="base model") as err:
        LocalModel(tmp_path)
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------------------------------------
# (c) the loopback server and the HTTP generator


def _get(url):
    with urllib.request.urlopen(url, timeout=30) as resp:
        return json.loads(resp.read())


def _post(url, body):
    req = urllib.request.Request(url, json.dumps(body).encode(), method="POST")
    req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=120) as resp:
            return resp.status, json.loads(resp.read())
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read())


def test_the_server_speaks_the_openai_shape(server, eval_samples):
    assert _get(f"{server.url}/v1/models")["data"][0]["id"] == "tiny"
    msgs = build_messages(eval_samples[0], "dsl")
    status, obj = _post(
        f"{server.url}/v1/chat/completions",
        {"model": "tiny", "messages": msgs, "max_tokens": 4, "temperature": 0},
    )
    assert status == 200 and obj["object"] == "chat.completion"
    choice = obj["choices"][0]
    assert choice["message"]["role"] == "assistant" and choice["finish_reason"] == "length"
    assert obj["usage"]["completion_tokens"] == 4
    status, obj = _post(f"{server.url}/v1/chat/completions", {"model": "other", "messages": msgs})
    assert status == 404 and "does not exist" in obj["error"]["message"]
    status, obj = _post(f"{server.url}/v1/chat/completions", {"messages": msgs, "n": 2})
    assert status == 400
    # a grammar naming a special token the tokenizer lacks is refused, as vLLM refuses it
    bad = {"messages": msgs, "max_tokens": 2, "structured_outputs": {"grammar": "start: <nope>"}}
    status, obj = _post(f"{server.url}/v1/chat/completions", bad)
    assert status == 400 and "unknown special token" in obj["error"]["message"]
    assert drop_unknown_special(("<nope>", "<code>"), obj["error"]["message"]) == ("<code>",)


def test_the_tiny_model_through_the_server_end_to_end(server, eval_samples, pool):
    gen = OpenAIGenerator(server.url, max_new_tokens=MAX_NEW, concurrency=2)
    assert gen.model == "tiny"
    res = evaluate(eval_samples, gen, "dsl", progress=False, pool=pool)
    assert len(res.records) == len(eval_samples)
    assert all(r["failure"] == "not executable" and r["gen_error"] is None for r in res.records)
    assert all(r["grammar_ignored"] is None for r in res.records)
    assert res.config["endpoint"] == server.url


def test_the_server_constrains_decoding_to_the_answer_grammar(server, eval_samples, pool):
    gen = OpenAIGenerator(server.url, grammar=True, max_new_tokens=MAX_NEW, concurrency=1)
    res = evaluate(eval_samples, gen, "dsl", progress=False, pool=pool)
    assert gen.special == TAGS  # the tiny tokenizer has the four tags as tokens
    assert not res.warnings
    for r in res.records:
        assert r["grammar_ignored"] is False, r["answer"]
        assert r["answer"].startswith("<think>")
        assert answer_conforms(r["answer"], truncated=r["finish_reason"] == "length")
        comp = parse_completion(r["answer"])
        if r["finish_reason"] == "stop":  # a finished answer: its mission parses
            assert comp.format_ok and code_parses(comp.code)
    # without the grammar, the same random model writes no schema at all
    free = OpenAIGenerator(server.url, max_new_tokens=MAX_NEW, retries=0)
    texts = free.generate([build_messages(s, "dsl") for s in eval_samples])
    assert not any(answer_conforms(t, truncated=True) for t in texts)


def test_a_server_that_ignores_the_grammar_is_caught(tiny, eval_samples, pool):
    from m3pdsl.evaluate.server import ChatApp, ChatServer

    with ChatServer(ChatApp(tiny, "tiny", honour_grammar=False)) as srv:
        gen = OpenAIGenerator(srv.url, grammar=True, max_new_tokens=16, retries=0)
        res = evaluate(eval_samples[:2], gen, "dsl", progress=False, pool=pool)
    assert all(r["grammar_ignored"] is True for r in res.records)
    assert res.metrics["generation"]["grammar_ignored"] == 2
    assert res.warnings and "ignored the grammar" in res.warnings[0]


def test_an_unreachable_endpoint_is_one_line():
    with pytest.raises(GeneratorError, match=r"cannot reach http://127\.0\.0\.1:9/v1/models"):
        OpenAIGenerator("http://127.0.0.1:9/v1")


def test_the_answer_grammar_takes_every_reference_answer(eval_samples):
    for s in eval_samples:
        t = target(s, "dsl")
        assert answer_conforms(t)
        assert answer_conforms(t[: len(t) // 2], truncated=True)
        assert not answer_conforms(t[: len(t) // 2])
        assert not answer_conforms(t.replace("<code>", "<code>\nagent {"))
    assert not answer_conforms("\n<think>x</think><code></code>")  # nothing before <think>
    assert answer_conforms("<think>x</think>\n<code>\n# a comment\n</code>")
    assert answer_grammar(("<think>",)).count("<think>") == 2
    with pytest.raises(ValueError, match="not answer tags"):
        answer_grammar(("<tool>",))


# ---------------------------------------------------------------------------------------------
# (d) an answer that loops


def test_a_looping_answer_scores_zero_and_the_run_goes_on(small_bench, pool):
    fam = [s for s in load_samples(small_bench) if s["family"] == "footstep+ik"]
    one, two = [s for s in fam if s["split"] != "sft"][:2]
    loop = "<think>spin</think><code>while True:\n    pass\n</code>"
    boom = "<think>fail</think><code>raise RuntimeError('boom')\n</code>"
    gen = FixedGenerator([loop, target(two, "python"), boom])
    res = evaluate([one, two, one], gen, "python", time_limit=10, progress=False, pool=pool)
    looped, solved, raised = res.records
    assert not looped["correct"] and looped["failure"] == "not executable"
    assert looped["api"] == 0.0 and "timeout" in (looped["error"] or "")
    assert solved["correct"], solved["error"]
    assert not raised["correct"] and "boom" in raised["error"]
    assert res.metrics["all"]["sr"] == round(100 / 3, 2)


# ---------------------------------------------------------------------------------------------
# metrics and (e) the command line


def test_single_and_multi_modal_figures_are_macro_averages():
    rec = scored
    records = [rec("uav", "single", True)] * 3 + [rec("ik", "single", False)]
    records += [rec("multi-uav", "multi", True)]
    m = compute_metrics(records)
    assert m["per_family"]["uav"]["sr"] == 100.0 and m["per_family"]["ik"]["sr"] == 0.0
    assert m["single_modal"]["sr"] == 50.0  # macro: each family weighs the same
    assert m["all"]["sr"] == 80.0  # pooled
    assert m["multi_modal"]["sr"] == 100.0
    assert m["failures"] == {
        "unsuccessful": 1,
        "counts": {
            "not executable": 0,
            "wrong primitive": 0,
            "insufficient discretization": 0,
            "semantic": 1,
        },
        "shares": {
            "not executable": 0.0,
            "wrong primitive": 0.0,
            "insufficient discretization": 0.0,
            "semantic": 100.0,
        },
    }


def test_runs_of_one_evaluation_average_with_their_spread():
    def rec(i, ok):
        return scored("uav", "single", ok, name=f"uav-{i}", path_length_ratio=1.0 + i)

    runs = [
        compute_metrics([rec(0, True), rec(1, True), rec(2, False), rec(3, False)]),
        compute_metrics([rec(0, True), rec(1, True), rec(2, True), rec(3, False)]),
        compute_metrics([rec(0, True), rec(1, True), rec(2, True), rec(3, True)]),
    ]
    m = mean_over_runs(runs)
    assert m["single_modal"]["sr"] == 75.0 and m["single_modal"]["sr_std"] == 25.0
    assert m["per_family"]["uav"]["sr"] == 75.0 and m["all"]["n"] == 4  # counts stay
    assert m["all"]["api"] == 100.0 and m["all"]["api_std"] == 0.0
    assert m["failures"]["counts"]["semantic"] == 1.0  # (2 + 1 + 0) / 3
    one = mean_over_runs(runs[:1])
    assert one["single_modal"]["sr"] == 50.0 and one["single_modal"]["sr_std"] == 0.0
    with pytest.raises(ValueError):
        mean_over_runs([])


def test_the_cli_writes_json_markdown_and_a_chart(small_bench, server, tmp_path, capfd):
    from m3pdsl.cli import main

    out = tmp_path / "oracle"
    rc = main(f"eval --model oracle --bench {small_bench} --limit 2 --out {out}".split())
    assert rc == 0
    printed = capfd.readouterr().out
    assert "| family |" in printed and "single-modal" in printed
    data = json.loads((out / "results.json").read_text())
    assert data["metrics"]["all"]["sr"] == 100.0 and len(data["records"]) == 2
    assert (out / "results.md").read_text().startswith("# Evaluation: oracle")
    assert (out / "per_family.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # metrics as JSON on stdout: the scoring workers' solvers print nothing there
    args = f"--bench {small_bench} --limit 1 --json --out {tmp_path / 'oracle_json'}".split()
    rc = main(["eval", "--model", "oracle", *args])
    assert rc == 0 and json.loads(capfd.readouterr().out)["all"]["sr"] == 100.0
    # an endpoint, constrained, metrics as JSON
    out = tmp_path / "served"
    args = f"--limit 1 --grammar --max-new-tokens 8 --json --out {out}".split()
    rc = main(["eval", "--model", server.url, "--bench", str(small_bench), *args])
    assert rc == 0
    metrics = json.loads(capfd.readouterr().out)
    assert metrics["generation"]["grammar_ignored"] == 0
    assert {p.name for p in out.iterdir()} == {"results.json", "results.md", "per_family.png"}
    # bad usage: one line, exit 2
    assert main(["eval", "--model", str(tmp_path / "nope"), "--bench", str(small_bench)]) == 2
    assert "no such folder" in capfd.readouterr().err


def test_the_cli_repeats_a_sampled_evaluation_and_reports_mean_and_spread(
    small_bench, tiny_dir, tmp_path, capsys
):
    from m3pdsl.cli import main

    out = tmp_path / "runs"
    args = ["eval", "--model", str(tiny_dir), "--bench", str(small_bench), "--limit", "2"]
    args += ["--max-new-tokens", "8", "--workers", "1", "--out", str(out)]
    assert main([*args, "--temperature", "0.8", "--seed", "5", "--runs", "2"]) == 0
    data = json.loads((out / "results.json").read_text())
    assert data["config"]["runs"] == 2 and data["config"]["seeds"] == [5, 6]
    assert [r["seed"] for r in data["runs"]] == [5, 6]
    assert all(len(r["records"]) == 2 for r in data["runs"])
    # another seed, other answers: the runs are separate draws
    answers = [[rec["answer"] for rec in r["records"]] for r in data["runs"]]
    assert answers[0] != answers[1]
    assert data["metrics"]["single_modal"]["sr_std"] >= 0.0
    md = (out / "results.md").read_text()
    assert "2 runs (seeds 5, 6)" in md and " ± " in md
    capsys.readouterr()
    assert main([*args, "--runs", "2"]) == 2  # greedy runs would all agree
    assert "--temperature above 0" in capsys.readouterr().err
