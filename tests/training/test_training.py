"""SFT and GRPO end to end on a tiny model built from the bench, with the real solver rewards.

No mocks: the tokenizer is trained on the small bench, the model is a random tiny Qwen3, the
rewards compile and solve in the warm killable pool, and hostile answers run in the sandbox.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import pytest

pytest.importorskip("trl")
pytest.importorskip("peft")

from m3pdsl.bench.oracle import load_samples
from m3pdsl.lm import parse_completion, target
from training.data import load_split, prompt_messages, row, sample_of, to_dataset
from training.rewards import (
    PAPER_REWARD_WEIGHTS,
    REWARDS,
    RewardScorer,
    completion_text,
    total_reward,
)


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: on two busy cores, a second thread's spin-waits cost 5 to 10 times."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def tiny(small_bench, tmp_path_factory) -> Path:
    from m3pdsl.lm.tiny import build_tiny

    out = tmp_path_factory.mktemp("tiny")
    build_tiny(out, load_samples(small_bench, "grpo"), size="test", vocab_size=1024)
    return out


def _conv(text: str) -> list[dict]:
    return [{"role": "assistant", "content": text}]


# ---------------------------------------------------------------------------------------------
# Datasets


def test_datasets_both_formats(small_bench):
    samples = load_split(small_bench, "sft")
    for fmt in ("dsl", "python"):
        ds = to_dataset(samples, fmt, "paper")
        assert len(ds) == len(samples)
        r = ds[0]
        assert [m["role"] for m in r["prompt"]] == ["system", "user"]
        assert r["completion"] == _conv(target(samples[0], fmt))
        assert parse_completion(r["completion"][0]["content"]).format_ok
        assert sample_of(r) == samples[0]
        assert r["required_primitives"] == samples[0]["required_primitives"]
    short = row(samples[0], "dsl", "short", with_target=False)
    assert [m["role"] for m in short["prompt"]] == ["user"]
    assert "ENVIRONMENT" not in short["prompt"][0]["content"] and "completion" not in short
    with pytest.raises(ValueError, match="prompt style"):
        row(samples[0], "dsl", "long")
    with pytest.raises(ValueError, match="no samples"):
        load_split(small_bench, "sft", families=["no-such-family"])


# ---------------------------------------------------------------------------------------------
# Rewards, on hand-written answers


def test_reference_answers_get_every_reward(small_bench):
    samples = load_split(small_bench, "eval")
    for fmt in ("dsl", "python"):
        ds = to_dataset(samples, fmt, "short")
        with RewardScorer(fmt, workers=2, time_limit=20) as scorer:
            kwargs = {"prompts": ds["prompt"], "sample_json": ds["sample_json"]}
            comps = ds["completion"]
            for fn, (name, _, _) in zip(scorer.reward_funcs(), REWARDS, strict=True):
                assert fn.__name__ == f"reward_{name}"
                assert fn(completions=comps, **kwargs) == [1.0] * len(samples), (fmt, name)
            # scored once, then read from the cache by the other three functions
            assert scorer.stats["scored"] == len(samples)
            assert scorer.stats["cache_hits"] == 3 * len(samples)
            full = scorer.score(
                [sample_of(j) for j in ds["sample_json"]], [c[0]["content"] for c in comps]
            )
            assert total_reward(full[0]) == sum(PAPER_REWARD_WEIGHTS) == 5.0


def test_partial_and_zero_rewards(small_bench):
    s = next(x for x in load_split(small_bench, "eval") if x["expected_status"] == "solved")
    ref = target(s, "dsl")
    no_schema = ref.replace("<think>", "").replace("</think>", "")
    broken = ref.replace("</code>", "\nagent oops\n</code>")
    with RewardScorer("dsl", workers=1, time_limit=20) as scorer:
        scores = scorer.score([s, s, s], [no_schema, broken, "no answer at all"])
    # the code still runs without the schema: everything but R_format
    assert (scores[0]["format"], scores[0]["exec"], scores[0]["correct"]) == (False, True, True)
    assert scores[0]["api"] == 1.0
    # a syntax error: the schema holds, nothing ran
    assert scores[1]["format"] and not scores[1]["exec"] and scores[1]["api"] == 0.0
    assert total_reward(scores[2]) == 0.0
    assert completion_text("plain") == "plain" and completion_text(_conv("x")) == "x"


def test_a_group_has_an_advantage_where_its_answers_score_differently(small_bench):
    """`group_differs` on real scores: equal rewards give GRPO nothing; a missing schema
    differs in reward but not in correctness; a broken mission differs in both."""
    from training.grpo import group_differs

    s = next(x for x in load_split(small_bench, "eval") if x["expected_status"] == "solved")
    ref = target(s, "dsl")
    no_schema = ref.replace("<think>", "").replace("</think>", "")
    broken = ref.replace("</code>", "\nagent oops\n</code>")
    with RewardScorer("dsl", workers=1, time_limit=20) as scorer:
        right, unformatted, wrong, empty = scorer.score([s] * 4, [ref, no_schema, broken, "no"])
    assert not group_differs([right, right]) and not group_differs([right, right], "correct")
    assert group_differs([right, unformatted]) and not group_differs(
        [right, unformatted], "correct"
    )
    assert group_differs([right, wrong]) and group_differs([right, wrong], "correct")
    assert group_differs([wrong, empty]) and not group_differs([wrong, empty], "correct")
    assert group_differs([wrong, right], "greedy") and not group_differs([wrong, empty], "greedy")
    assert group_differs([right, wrong], "sharpen") and not group_differs([right, right], "sharpen")
    with pytest.raises(ValueError, match="must be one of"):
        group_differs([right], "loss")


def test_informative_prompts_samples_each_prompt_and_drops_groups_of_equal_rewards(
    tiny, small_bench
):
    """A random model's answers all score 0: every group is all wrong with equal rewards, so
    nothing is kept, and each candidate is counted once."""
    from training.grpo import informative_prompts

    samples = load_split(small_bench, "grpo")[:3]
    kwargs = {"answers": 2, "temperature": 1.0, "max_new_tokens": 16, "batch_size": 4}
    with RewardScorer("dsl", workers=1, time_limit=5, timeout=20) as scorer:
        kept, stats = informative_prompts(
            tiny, samples, "dsl", scorer=scorer, progress=False, **kwargs
        )
        assert kept == []
        assert stats == {"candidates": 3, "kept": 0, "all_right": 0, "all_wrong": 3, "families": {}}
        # by greedy: each greedy answer is wrong, so each prompt is sampled, and none is right
        kept, stats = informative_prompts(
            tiny, samples, "dsl", scorer=scorer, by="greedy", progress=False, **kwargs
        )
        assert kept == [] and stats["greedy_right"] == 0 and stats["all_wrong"] == 3
        # by sharpen: only prompts the greedy answer gets right are sampled, and there is none
        kept, stats = informative_prompts(
            tiny, samples, "dsl", scorer=scorer, by="sharpen", progress=False, **kwargs
        )
        assert kept == [] and stats["candidates"] == 3 and stats["greedy_right"] == 0
        assert stats["all_right"] == stats["all_wrong"] == 0  # nothing sampled
    with pytest.raises(ValueError, match="at least 2"):
        informative_prompts(tiny, samples, "dsl", answers=1)


HOSTILE = {
    "loop": "while True:\n    pass\n",
    "kill the parent": "import os, signal\nos.kill(os.getppid(), signal.SIGKILL)\n",
    "exit": "import os\nos._exit(3)\n",
}


def test_hostile_python_answers_score_zero_within_the_timeout(small_bench):
    s = load_split(small_bench, "eval")[0]
    texts = [f"<think>x</think>\n<code>\n{code}</code>" for code in HOSTILE.values()]
    texts.append(target(s, "python"))  # a good answer in the same batch still scores
    # the pool's wall-clock limit (15 s: a fresh worker and the sandbox each start a Python that
    # imports the solver stack, seconds on busy cores) is far below the sandbox's own (60 s):
    # the pool kills the loop
    with RewardScorer("python", workers=2, time_limit=60, timeout=15) as scorer:
        t0 = time.monotonic()
        scores = scorer.score([s] * len(texts), texts)
        elapsed = time.monotonic() - t0
    for name, sc in zip(HOSTILE, scores, strict=False):
        assert not sc["exec"] and not sc["correct"] and sc["api"] == 0.0, (name, sc["error"])
    assert scores[-1]["correct"], scores[-1]["error"]
    # a scoring the pool stopped scores 0 on all four rewards, the schema's included
    assert scores[0]["error"].startswith("timeout"), scores[0]["error"]
    assert total_reward(scores[0]) == 0.0
    assert scorer.stats["timeouts"] >= 1
    # two workers, four answers, one killed at 15 s: never the sandbox's 60 s
    assert elapsed < 55, elapsed


# ---------------------------------------------------------------------------------------------
# Training


@pytest.fixture(scope="module")
def sft_adapter(tiny, small_bench, tmp_path_factory) -> tuple[Path, dict]:
    from training.sft import train_sft

    out = tmp_path_factory.mktemp("sft")
    ds = to_dataset(load_split(small_bench, "sft"), "dsl", "short")
    info = train_sft(
        tiny,
        ds,
        out,
        max_steps=3,
        per_device_train_batch_size=2,
        gradient_accumulation_steps=1,
        learning_rate=1e-3,
        max_length=1024,
        logging_steps=1,
    )
    return out, info


def test_sft_with_lora_saves_an_hf_adapter(sft_adapter, tiny):
    from peft import AutoPeftModelForCausalLM, PeftConfig

    out, info = sft_adapter
    assert info["steps"] == 3 and info["lora"]
    assert info["losses"] and all(math.isfinite(x) for x in info["losses"])
    cfg = PeftConfig.from_pretrained(str(out))
    assert cfg.r == 16 and cfg.lora_alpha == 32
    assert set(cfg.target_modules) == {
        "q_proj",
        "k_proj",
        "v_proj",
        "o_proj",
        "gate_proj",
        "up_proj",
        "down_proj",
    }
    assert Path(cfg.base_model_name_or_path) == Path(tiny).resolve()
    model = AutoPeftModelForCausalLM.from_pretrained(str(out))
    assert any("lora_A" in n for n, _ in model.named_parameters())
    assert (out / "tokenizer.json").exists()
    assert json.loads((out / "training_info.json").read_text())["stage"] == "sft"


@pytest.mark.slow
def test_grpo_steps_with_real_rewards(sft_adapter, small_bench, tmp_path):
    from peft import PeftConfig

    from training.grpo import train_grpo

    adapter, _ = sft_adapter
    samples = load_split(small_bench, "grpo", families=["footstep", "finger-selection"])
    ds = to_dataset(samples, "dsl", "short", with_target=False)
    t0 = time.monotonic()
    info = train_grpo(
        adapter,
        ds,
        tmp_path / "grpo",
        "dsl",
        max_steps=2,
        per_device_train_batch_size=4,
        num_generations=2,
        max_completion_length=24,
        learning_rate=1e-4,
        reward_time_limit=5,
        reward_timeout=20,
    )
    assert time.monotonic() - t0 < 170
    assert info["steps"] == 2 and info["lora"]
    assert len(info["rewards"]) == 2
    for h in info["rewards"]:
        for name, *_ in REWARDS:
            assert math.isfinite(h[f"rewards/reward_{name}/mean"])
        assert 0.0 <= h["reward"] <= 5.0
    # 2 steps x 4 completions, each scored once; each function after the first reads the cache
    stats = info["reward_stats"]
    assert 1 <= stats["scored"] <= 8 and stats["cache_hits"] >= 3 * stats["scored"]
    assert info["config"]["beta"] == 0.0 and info["config"]["reward_weights"] == [1, 2, 1, 1]
    # GRPO continued the SFT adapter: the checkpoint is an adapter on the same base
    cfg = PeftConfig.from_pretrained(str(tmp_path / "grpo"))
    assert (
        cfg.base_model_name_or_path
        == PeftConfig.from_pretrained(str(adapter)).base_model_name_or_path
    )


def test_paper_defaults():
    from training.grpo import PAPER_GRPO, grpo_config
    from training.sft import PAPER_SFT, sft_config

    s = sft_config("/tmp/unused-sft")
    assert (s.learning_rate, s.per_device_train_batch_size, s.gradient_accumulation_steps) == (
        2e-4,
        2,
        4,
    )
    assert (s.max_length, s.weight_decay, s.num_train_epochs) == (8192, 0.01, 1)
    assert PAPER_SFT["warmup_steps"] == 0.1 == PAPER_GRPO["warmup_steps"]
    g = grpo_config("/tmp/unused-grpo")
    assert (g.max_steps, g.per_device_train_batch_size, g.num_generations) == (800, 4, 4)
    assert (g.learning_rate, g.beta, g.gradient_accumulation_steps) == (2e-6, 0.0, 1)
    assert (g.temperature, g.top_p, g.top_k, g.min_p) == (0.6, 0.95, 50, 0.1)
    assert g.reward_weights == [1.0, 2.0, 1.0, 1.0] and g.weight_decay == 0.001
    with pytest.raises(ValueError, match="vLLM"):
        grpo_config("/tmp/unused-grpo", grammar=True)


def test_grpo_grammar_settings_for_vllm(tiny):
    pytest.importorskip("llguidance")
    from training.common import load_tokenizer
    from training.grammar import special_tags, vllm_generation_kwargs
    from training.grpo import grpo_config

    tok = load_tokenizer(tiny)
    assert special_tags(tok) == ("<think>", "</think>", "<code>", "</code>")
    dsl = vllm_generation_kwargs("dsl", tok)["structured_outputs"]["grammar"]
    assert "mission: statement*" in dsl and '("<think>" | <think>)' in dsl
    assert "regex" in vllm_generation_kwargs("python")["structured_outputs"]
    # TRL has no grammar field: it goes to vLLM's StructuredOutputsParams by generation_kwargs
    g = grpo_config("/tmp/unused-grpo", use_vllm=True, grammar=True, tokenizer=tok)
    assert g.use_vllm and g.vllm_mode == "colocate"
    assert g.generation_kwargs["structured_outputs"]["grammar"] == dsl
    assert g.vllm_importance_sampling_correction is False


def test_number_perturbation_moves_instruction_and_answer_together(small_bench):
    import random
    import re

    from training.augment import augmented, perturb_numbers

    dec = re.compile(r"(?<![\w.])-?\d+\.\d+(?![\w.])")
    for s in load_samples(small_bench):
        v = perturb_numbers(s, random.Random(0))
        assert v["instruction"] != s["instruction"] and v["id"].endswith("#aug")
        moved = {float(x) for x in dec.findall(v["instruction"])}
        for fmt in ("mission", "reference_program"):
            for x in dec.findall(v[fmt]):
                f = float(x)
                # every non-whole number of the answer is one the instruction now states (the
                # program's own constants, e.g. a side width, are left as they were)
                assert f == int(f) or f in moved or x in s[fmt], (s["id"], fmt, x)
        # integers (counts, steps, names' digits) never move
        ints = re.compile(r"(?<![\w.])\d+(?![\w.])")
        assert ints.findall(v["mission"]) == ints.findall(s["mission"])
    rows = augmented(load_samples(small_bench, "sft"), 3)
    assert len(rows) == 3 * len(load_samples(small_bench, "sft"))
    assert len({r["id"] for r in rows}) == len(rows)


def test_reworded_variants_state_every_number_their_mission_copies(small_bench):
    from m3pdsl.lm.numbers import NUMBER_RE, delexicalize, encode_answer
    from training.augment import augmented

    base = load_samples(small_bench, "grpo")
    rows = augmented(base, 3, seed=0, reword=True)
    assert len(rows) == 3 * len(base)
    variants = rows[len(base) :]

    # other words or another order (numbers aside) for most variants
    def words(text: str) -> str:
        return NUMBER_RE.sub("#", text)

    changed = sum(
        words(v["instruction"]) != words(s["instruction"])
        for v, s in zip(variants, base * 2, strict=True)
    )
    assert changed >= len(variants) // 2, changed
    for v in variants:
        _, table = delexicalize(f"INSTRUCTION:\n{v['instruction']}")
        code = encode_answer(target(v, "dsl"), table).split("<code>")[1]
        assert not NUMBER_RE.findall(code), v["id"]


def test_checked_variants_are_scored_against_their_own_geometry(small_bench):
    """A GRPO prompt made from a variant is judged by the variant's mission: its IR and
    environment are the variant's, and its reference answer scores correct against them."""
    from m3pdsl.bench.generate import environment
    from m3pdsl.compiler import compile_text
    from m3pdsl.lm import score_completion
    from training.augment import checked_variants

    base = load_samples(small_bench, "grpo")
    kept = checked_variants(base, "dsl", seed=3, workers=1, time_limit=10.0)
    assert kept, "no variant of the small bench solves"
    by_id = {s["id"]: s for s in base}
    moved = 0
    for v in kept:
        original = by_id[v["id"].removesuffix("#aug1@3")]
        mission = compile_text(v["mission"], "variant.m3p")
        assert v["ir"] == mission.model_dump_json()
        assert v["environment"] == environment(mission)
        assert v["metrics"] == {}
        moved += v["ir"] != original["ir"]
        assert score_completion(v, target(v, "dsl"), time_limit=10.0)["correct"], v["id"]
    assert moved >= len(kept) // 2, moved


def test_number_copy_rows_ask_for_the_instructions_numbers_in_order(small_bench):
    from training.augment import COPY_HEADER, number_copy_row, with_copy_rows

    samples = load_samples(small_bench, "sft")
    for s in samples:
        r = number_copy_row(s)
        (user,) = r["prompt"]
        assert user["content"] == f"{COPY_HEADER}\n{s['instruction']}"
        numbers = r["completion"][0]["content"].split(" ")
        assert numbers and all(float(x) == float(x) for x in numbers)
        # in the instruction's order, and no digit of a name (`box2`) among them
        at = 0
        for x in numbers:
            at = s["instruction"].index(x, at) + len(x)
    toy = {"instruction": "`box2` spans (1.5, -2) to (3.25, 4.0); `uav1` has 12 steps."}
    assert number_copy_row(toy)["completion"][0]["content"] == "1.5 -2 3.25 4.0 12"
    rows = [{"prompt": [], "completion": []} for _ in samples]
    mixed = with_copy_rows(rows, samples, share=0.5, seed=0)
    copies = [m for m in mixed if m["prompt"]]
    assert 0 < len(copies) < len(samples) and mixed == with_copy_rows(rows, samples, 0.5, 0)


# ---------------------------------------------------------------------------------------------
# Number placeholders


@pytest.fixture(scope="module")
def tiny_placeholders(small_bench, tmp_path_factory) -> Path:
    from m3pdsl.lm.tiny import build_tiny

    out = tmp_path_factory.mktemp("tiny_ph")
    build_tiny(
        out, load_samples(small_bench, "grpo"), size="test", vocab_size=1024, placeholders=True
    )
    return out


def test_a_placeholder_model_reads_and_writes_numbers_as_single_tokens(
    tiny_placeholders, tiny, small_bench
):
    from m3pdsl.evaluate.generators import GeneratorError, LocalModel, TransformersGenerator
    from m3pdsl.lm.numbers import PLACEHOLDER_TOKENS, encode_answer

    lm = LocalModel(tiny_placeholders)
    assert lm.placeholders and not LocalModel(tiny).placeholders
    assert lm.placeholder_scheme == "occurrence"
    s = load_split(small_bench, "eval", families=["footstep"])[0]
    r = row(s, "dsl", "short", placeholders=True)
    ids, table = lm.prompt_ids(prompt_messages(s, "dsl", "short"))
    assert table == json.loads(r["number_table"]) and table
    text = lm.tokenizer.apply_chat_template(r["prompt"], add_generation_prompt=True, tokenize=False)
    assert ids == lm.tokenizer(text, add_special_tokens=False)["input_ids"]
    # the prompt holds each placeholder as one token, and no digit of a coordinate
    vocab = lm.tokenizer.get_vocab()
    assert vocab[PLACEHOLDER_TOKENS[0]] in ids
    # a model's answer in placeholders decodes to the reference mission
    answer = encode_answer(target(s, "dsl"), table)
    assert answer == r["completion"][0]["content"] and "<N0>" in answer
    answer_ids = lm.tokenizer(answer, add_special_tokens=False)["input_ids"]
    assert lm.decode(answer_ids, table) == target(s, "dsl")
    with pytest.raises(GeneratorError, match="placeholders"):
        TransformersGenerator(lm, grammar=True)


def test_a_prompt_only_gets_the_placeholders_it_has(tiny_placeholders):
    """The random model samples placeholders freely; with the prompt's table it samples none
    that the prompt lacks (so every placeholder of the answer decodes to a number)."""
    from m3pdsl.evaluate.generators import LocalModel
    from m3pdsl.lm.numbers import PLACEHOLDER_TOKENS

    lm = LocalModel(tiny_placeholders)
    ids, table = lm.prompt_ids([{"role": "user", "content": "go from (1.5, 2.5) to 0"}])
    assert len(table) == 3
    known = set(lm.tokenizer.convert_tokens_to_ids(list(PLACEHOLDER_TOKENS[:3])))
    every = set(lm.tokenizer.convert_tokens_to_ids(list(PLACEHOLDER_TOKENS)))
    free = [lm.generate_batch([ids], 300, 1.5, 1.0, seed)[0][0] for seed in range(3)]
    masked = [lm.generate_batch([ids], 300, 1.5, 1.0, seed, [table])[0][0] for seed in range(3)]
    assert any(t in every - known for out in free for t in out)
    assert not any(t in every - known for out in masked for t in out)
    assert any(t in known for out in masked for t in out)


def test_grpo_rollouts_only_get_the_placeholders_their_prompt_has(tiny_placeholders):
    """The same mask for TRL's rollouts: `mask_rollout_placeholders` wraps the generate that
    GRPO calls, under a PEFT wrapper too, reading each row's placeholders from its prompt."""
    import torch
    from peft import get_peft_model

    from m3pdsl.evaluate.generators import LocalModel
    from m3pdsl.lm.numbers import PLACEHOLDER_TOKENS
    from training.common import lora_config
    from training.grpo import mask_rollout_placeholders

    lm = LocalModel(tiny_placeholders)
    tok = lm.tokenizer
    rows = [
        lm.prompt_ids([{"role": "user", "content": "go from (1.5, 2.5) to 0"}])[0],
        lm.prompt_ids([{"role": "user", "content": "go to 4"}])[0],
    ]
    width = max(map(len, rows))
    pad = tok.pad_token_id if tok.pad_token_id is not None else 0
    ids = torch.tensor([[pad] * (width - len(r)) + r for r in rows])
    attn = torch.tensor([[0] * (width - len(r)) + [1] * len(r) for r in rows])
    every = tok.convert_tokens_to_ids(list(PLACEHOLDER_TOKENS))

    def generate(model, seed, **kwargs):
        torch.manual_seed(seed)
        return model.generate(
            input_ids=ids, attention_mask=attn, do_sample=True, pad_token_id=pad, **kwargs
        )

    def sample(model, seed):
        return generate(model, seed, temperature=1.5, max_new_tokens=200)[:, width:].tolist()

    free = [sample(lm.model, seed) for seed in range(3)]
    assert any(t in every[3:] for out in free for t in out[0])
    model = get_peft_model(lm.model, lora_config(4, 8))
    mask_rollout_placeholders(model, tok)
    masked = [sample(model, seed) for seed in range(3)]
    assert not any(t in every[3:] for out in masked for t in out[0])
    assert not any(t in every[1:] for out in masked for t in out[1])
    # at every step, exactly the prompt's own placeholders keep a chance
    out = generate(
        model, 0, top_k=0, max_new_tokens=5, output_scores=True, return_dict_in_generate=True
    )
    for step in out.scores:
        finite = torch.isfinite(step[:, every])
        assert finite[0].tolist() == [True] * 3 + [False] * (len(every) - 3)
        assert finite[1].tolist() == [True] + [False] * (len(every) - 1)


def test_rewards_score_placeholder_answers_with_their_numbers(small_bench):
    samples = load_split(small_bench, "eval", families=["footstep", "finger-selection"])
    ds = to_dataset(samples, "dsl", "short", placeholders=True)
    with RewardScorer("dsl", workers=2, time_limit=20) as scorer:
        correct = scorer.reward_func("correct")
        kw = {"completions": ds["completion"], "sample_json": ds["sample_json"]}
        assert correct(number_table=ds["number_table"], **kw) == [1.0] * len(samples)
        # without the table the placeholders are not numbers: nothing parses
        assert correct(**kw) == [0.0] * len(samples)


def test_a_dataset_must_match_the_models_placeholders(
    tiny, tiny_placeholders, small_bench, tmp_path
):
    from training.common import writes_placeholders
    from training.sft import train_sft

    assert writes_placeholders(tiny_placeholders) == "occurrence"
    assert writes_placeholders(tiny) is None
    samples = load_split(small_bench, "sft")
    with pytest.raises(ValueError, match="placeholders='occurrence'"):
        train_sft(tiny_placeholders, to_dataset(samples, "dsl", "short"), tmp_path / "a")
    with pytest.raises(ValueError, match="tokenizer has none"):
        train_sft(tiny, to_dataset(samples, "dsl", "short", placeholders=True), tmp_path / "b")
    value = to_dataset(samples, "dsl", "short", placeholders="value")
    with pytest.raises(ValueError, match="by 'value' but the model by 'occurrence'"):
        train_sft(tiny_placeholders, value, tmp_path / "c")
    # a tokenizer from before the schemes (the tokens, no field) numbers by value
    legacy = tmp_path / "legacy"
    shutil.copytree(tiny_placeholders, legacy)
    cfg = json.loads((legacy / "tokenizer_config.json").read_text())
    assert cfg.pop("number_placeholders") == "occurrence"
    (legacy / "tokenizer_config.json").write_text(json.dumps(cfg))
    assert writes_placeholders(legacy) == "value"
    from m3pdsl.evaluate.generators import LocalModel

    twice = [{"role": "user", "content": "from (1.5, 2) to (1.5, 0)"}]
    assert LocalModel(legacy).prompt_ids(twice)[1] == ["1.5", "2", "0"]
    assert LocalModel(tiny_placeholders).prompt_ids(twice)[1] == ["1.5", "2", "1.5", "0"]


@pytest.mark.slow
def test_the_cpu_demo_runs_every_stage_with_placeholders(small_bench, tmp_path):
    """`training.demo_cpu` with its defaults (placeholders, reworded augmented warm-up) and
    GRPO on fresh variants without min-p, cut down to a few steps: every stage runs and the
    table's numbers come from real evaluations."""
    from training.common import cpu_has_native_bf16
    from training.demo_cpu import main

    out = tmp_path / "demo"
    args = ["--bench", str(small_bench), "--out", str(out), "--formats", "dsl"]
    args += ["--families", "footstep", "finger-selection", "--size", "test", "--vocab-size", "512"]
    args += ["--warmup-epochs", "2", "--grpo-steps", "1", "--grpo-batch", "4"]
    args += ["--grpo-recipe", "paper", "--grpo-variants", "--grpo-min-p", "0"]
    args += ["--eval-limit", "2", "--workers", "1", "--eval-time-limit", "10"]
    assert main(args) == 0
    doc = json.loads((out / "demo.json").read_text())
    rec = doc["summary"]["dsl"]
    assert rec["n_eval"] == 2 and 0.0 <= rec["sr_single_grpo"] <= 100.0
    assert doc["settings"]["placeholders"] and doc["settings"]["reword"]
    # the paper recipe's values where no flag overrides them
    got = doc["settings"]
    assert (got["num_generations"], got["grpo_lr"], got["grpo_filter"]) == (4, 2e-4, 0)
    # bf16 autocast by default where the CPU computes bf16 natively, fp32 elsewhere
    assert doc["settings"]["bf16"] is cpu_has_native_bf16()
    assert json.loads((out / "dsl" / "eval_grpo.json").read_text())["records"]
    grpo = json.loads((out / "dsl" / "grpo" / "training_info.json").read_text())
    assert grpo["config"]["min_p"] == 0.0 and "fresh variants" in grpo["label"]
    # the prompts GRPO saw are kept, and a rerun can read them instead of making new variants
    saved = out / "dsl" / "grpo" / "prompts.jsonl"
    lines = saved.read_text().splitlines()
    assert len(lines) == grpo["samples"] and all(json.loads(x)["ir"] for x in lines)
    again = tmp_path / "again"
    shutil.copytree(out, again)
    rerun_args = [*args, "--out", str(again), "--stages", "grpo", "--force"]
    assert main([*rerun_args, "--grpo-prompts", str(saved)]) == 0
    rerun = json.loads((again / "dsl" / "grpo" / "training_info.json").read_text())
    assert rerun["samples"] == grpo["samples"] and rerun["steps"] == 1
    assert (again / "dsl" / "grpo" / "prompts.jsonl").read_text().splitlines() == lines
    with pytest.raises(SystemExit):
        main([*rerun_args, "--grpo-prompts", str(tmp_path / "missing.jsonl")])
    # the paper's protocol: sampled at temperature 0.6, several runs, their mean and spread
    sampled = [*args, "--out", str(again), "--stages", "eval_sft", "--force"]
    assert main([*sampled, "--eval-temperature", "0.6", "--eval-runs", "2"]) == 0
    ev = json.loads((again / "dsl" / "eval_sft.json").read_text())
    assert [r["seed"] for r in ev["runs"]] == [0, 1] and ev["config"]["runs"] == 2
    srs = [r["metrics"]["single_modal"]["sr"] for r in ev["runs"]]
    assert ev["metrics"]["single_modal"]["sr"] == pytest.approx(sum(srs) / 2, abs=1e-3)
    summary = json.loads((again / "demo.json").read_text())["summary"]["dsl"]
    assert summary["sr_single_sft_std"] == ev["metrics"]["single_modal"]["sr_std"] >= 0
    assert summary["eval_runs_sft"] == 2 and summary["eval_runs_grpo"] == 1
    with pytest.raises(SystemExit):  # greedy runs would all agree
        main([*sampled, "--eval-runs", "2"])
    # the initial model writes placeholders; asking for a literal-number run in its folder fails
    with pytest.raises(SystemExit):
        main([*args, "--no-placeholders"])


def test_the_cpu_demo_grpo_recipes_fill_what_no_flag_gives():
    """`--grpo-recipe` sets each GRPO setting no flag gives; a flag given wins."""
    from training.demo_cpu import GRPO_RECIPES, apply_recipe, build_parser

    parse = build_parser().parse_args
    a = apply_recipe(parse([]))
    assert a.grpo_recipe == "sharpen"
    assert {k: getattr(a, k) for k in GRPO_RECIPES["sharpen"]} == GRPO_RECIPES["sharpen"]
    a = apply_recipe(parse(["--grpo-recipe", "paper", "--grpo-lr", "5e-4", "--grpo-variants"]))
    assert (a.grpo_lr, a.grpo_variants, a.grpo_steps, a.grpo_min_p) == (5e-4, True, 30, 0.1)
    a = apply_recipe(parse(["--grpo-filter", "0", "--no-grpo-variants"]))
    assert (a.grpo_filter, a.grpo_variants, a.num_generations) == (0, False, 8)


@pytest.mark.slow
def test_the_cpu_demo_sharpen_recipe_keeps_the_sft_adapter_when_no_prompt_qualifies(
    small_bench, tmp_path
):
    """The default GRPO recipe samples only prompts whose greedy answer is right. A model after
    one epoch gets none right, so every group would score alike: GRPO has no gradient, and its
    checkpoint is the SFT adapter unchanged, with a record that says why."""
    from training.demo_cpu import main

    out = tmp_path / "sharpen"
    args = ["--bench", str(small_bench), "--out", str(out), "--formats", "dsl", "--size", "test"]
    args += ["--vocab-size", "512", "--families", "footstep", "--train-limit", "4"]
    args += ["--warmup-epochs", "1", "--eval-limit", "1", "--workers", "1"]
    args += ["--eval-time-limit", "10", "--stages", "tokenizer", "warmup", "sft", "eval_sft"]
    assert main([*args, "grpo"]) == 0
    doc = json.loads((out / "demo.json").read_text())
    assert doc["settings"]["grpo_recipe"] == "sharpen" and doc["settings"]["grpo_variants"]
    info = json.loads((out / "dsl" / "grpo" / "training_info.json").read_text())
    assert info["steps"] == 0 and info["samples"] == 0 and "no prompt" in info["skipped"]
    f = info["filter"]
    assert (f["answers"], f["by"], f["kept"], f["greedy_right"]) == (8, "sharpen", 0, 0)
    assert 0 < f["candidates"] <= 4 and "sharpen recipe" in info["label"]
    name = "adapter_model.safetensors"
    assert (out / "dsl" / "grpo" / name).read_bytes() == (out / "dsl" / "sft" / name).read_bytes()
    assert doc["summary"]["dsl"]["grpo_skipped"] == info["skipped"]


def test_the_cpu_demo_seed_draws_another_initial_model(small_bench, tmp_path):
    """`--seed` draws the initial weights (the tokenizer is the corpus's, the same for every
    seed), the folder records it, and a second seed in the same folder is refused."""
    from safetensors.torch import load_file

    from training.demo_cpu import main

    args = ["--bench", str(small_bench), "--formats", "dsl", "--size", "test"]
    args += ["--vocab-size", "512", "--families", "footstep", "--stages", "tokenizer"]
    for seed in (0, 1):
        assert main([*args, "--out", str(tmp_path / f"s{seed}"), "--seed", str(seed)]) == 0
    s0, s1 = (tmp_path / f"s{seed}" / "base" for seed in (0, 1))
    assert json.loads((s1 / "demo_base.json").read_text())["seed"] == 1
    assert (s0 / "tokenizer.json").read_text() == (s1 / "tokenizer.json").read_text()
    w0, w1 = (load_file(str(d / "model.safetensors")) for d in (s0, s1))
    assert w0.keys() == w1.keys()
    assert any(not (w0[k] == w1[k]).all() for k in w0 if w0[k].dim() == 2)
    with pytest.raises(SystemExit):
        main([*args, "--out", str(tmp_path / "s0"), "--seed", "1"])


def test_the_cpu_demo_trains_under_bf16_autocast_with_fp32_weights(small_bench, tmp_path):
    """`--bf16`: the supervised stages run under bf16 autocast (TrainingArguments' bf16 on the
    CPU), the label says so, and the checkpoints keep fp32 weights that moved."""
    import torch
    from safetensors.torch import load_file

    from training.demo_cpu import main

    out = tmp_path / "bf16"
    args = ["--bench", str(small_bench), "--out", str(out), "--formats", "dsl", "--size", "test"]
    args += ["--vocab-size", "512", "--families", "footstep", "finger-selection"]
    args += ["--warmup-epochs", "3", "--stages", "tokenizer", "warmup", "sft", "--bf16"]
    assert main(args) == 0
    for stage in ("warmup", "sft"):
        info = json.loads((out / "dsl" / stage / "training_info.json").read_text())
        assert info["config"]["bf16"] is True and info["label"].endswith("bf16 autocast")
        assert math.isfinite(info["train_loss"]) and info["steps"] > 0
    w0 = load_file(str(out / "base" / "model.safetensors"))
    w1 = load_file(str(out / "dsl" / "warmup" / "model.safetensors"))
    assert {t.dtype for t in w1.values()} == {torch.float32}
    assert any(not torch.equal(w0[k], w1[k]) for k in w0)


def test_the_cpu_demo_warmup_trains_within_its_cpu_budget(small_bench, tmp_path):
    """`--warmup-budget`: the warm-up stops when its CPU-minutes are spent, well before the
    epochs it may train at most, and its learning rate falls over the minutes, not the steps."""
    from training.common import CpuBudget
    from training.demo_cpu import main

    out = tmp_path / "budget"
    args = ["--bench", str(small_bench), "--out", str(out), "--formats", "dsl", "--size", "test"]
    args += ["--vocab-size", "512", "--families", "footstep", "--no-augment"]
    args += [
        "--warmup-epochs",
        "1000",
        "--warmup-budget",
        "0.15",
        "--stages",
        "tokenizer",
        "warmup",
    ]
    assert main(args) == 0
    info = json.loads((out / "dsl" / "warmup" / "training_info.json").read_text())
    assert info["stopped_by_budget"] and info["budget_cpu_s"] == pytest.approx(9.0)
    assert 0 < info["sample_epochs"] < 1000 and info["steps"] > 40  # two logs of 20 steps
    assert "0.15 CPU-minutes" in info["label"]
    assert info["config"]["lr_scheduler_type"] == "linear over the CPU budget"
    # the stage spends its budget and at most a step and the saving more
    assert 9.0 <= info["stage_cpu_s"] < 13.0
    lrs = info["learning_rates"]
    top = lrs.index(max(lrs))
    assert max(lrs) <= 3e-3 * (1 + 1e-6) and lrs[-1] < max(lrs)
    assert all(x >= y for x, y in zip(lrs[top:-1], lrs[top + 1 :], strict=True))
    summary = json.loads((out / "demo.json").read_text())["summary"]["dsl"]
    assert summary["warmup_steps"] == info["steps"]
    assert summary["warmup_epochs"] == info["sample_epochs"]
    with pytest.raises(SystemExit):
        main([*args, "--warmup-budget", "0"])
    with pytest.raises(ValueError, match="positive"):
        CpuBudget(0)
