"""Number-perturbation augmentation: variants of a sample whose coordinates are moved, the same
way in the instruction and in the answer.

Why: a tiny model trained from scratch on a few hundred samples for many epochs memorizes the
answers (the numbers of the training missions) instead of learning to copy the numbers of the
instruction it is given, and then writes a training sample's coordinates for an eval prompt.
In a variant every non-integer number of the instruction is moved by a small random amount, and
the answer (mission or program) gets the moved value wherever it had the old one, so the only
way to predict an answer's numbers is to read them from the instruction.

Only numbers written with decimals that are not whole (`1.43`, `-0.3`) are moved: whole values
and integers (step counts, contact counts, `3.0` that a mission prints as `3`, digits inside
names such as `box1`) stay, so a moved value never collides with an integer of the answer. A
value moved to a whole number is drawn again. Variants are for supervised imitation only: a
moved box may be thinner or a goal harder to reach, and nothing here is solved again; the `ir`
(used for the rationale's counts) is the original's.
"""

from __future__ import annotations

import random
import re
from collections.abc import Iterable

_DECIMAL = re.compile(r"(?<![\w.])-?\d+\.\d+(?![\w.])")


def _moved(value: float, rng: random.Random, scale: float) -> float:
    for _ in range(100):
        new = round(value + rng.uniform(-scale, scale), 2)
        if new != int(new) and abs(new) >= 0.01:
            return new
    return value


def perturb_numbers(sample: dict, rng: random.Random, scale: float = 0.15) -> dict:
    """A variant of `sample` (see the module docstring); its id gets a `#aug` suffix."""
    mapping: dict[float, float] = {}

    def sub(text: str, record: bool) -> str:
        def one(m: re.Match) -> str:
            v = float(m.group(0))
            if v == int(v):
                return m.group(0)
            if v not in mapping:
                if not record:
                    return m.group(0)
                mapping[v] = _moved(v, rng, scale)
            return repr(mapping[v])

        return _DECIMAL.sub(one, text)

    out = dict(sample)
    out["instruction"] = sub(sample["instruction"], record=True)
    out["mission"] = sub(sample["mission"], record=False)
    if sample.get("reference_program"):
        out["reference_program"] = sub(sample["reference_program"], record=False)
    out["id"] = f"{sample['id']}#aug"
    out["augmented"] = True
    return out


def _compiled(mission: str):
    """The mission's IR, or None when it no longer checks."""
    from m3pdsl.compiler import compile_text
    from m3pdsl.diagnostics import MissionError

    try:
        return compile_text(mission, "variant.m3p")
    except MissionError:
        return None


def reworded(sample: dict, mission_ir, rng) -> dict:
    """`sample` with its instruction written anew from `mission_ir` (the bench's own writer,
    `m3pdsl.bench.instructions.describe`, with another draw of phrasings and sentence order)."""
    from m3pdsl.bench.instructions import describe

    return dict(sample, instruction=describe(mission_ir, sample["family"], rng))


def augmented(
    samples: Iterable[dict], variants: int, seed: int = 0, reword: bool = False
) -> list[dict]:
    """The samples, then `variants - 1` perturbed variants of each (round by round). A variant
    whose mission no longer checks (a polygon moved out of convexity, a box turned inside out)
    is drawn again, up to three times, else the original stands in for it. With `reword`, a
    variant's instruction is also written anew from its mission (`reworded`): the same task in
    other words and another sentence order, so that where a number sits in the instruction
    changes too and a model cannot learn its place by heart."""
    base = list(samples)
    return base + [v for v, _ in _variants(base, variants, seed, reword)]


def _variants(base: list[dict], variants: int, seed: int, reword: bool):
    """The variants of `augmented`, round by round, each with its mission's IR (None where the
    original stands in for it and nothing needed the original's IR)."""
    import numpy as np

    rng = random.Random(seed)
    for k in range(1, variants):
        for i, s in enumerate(base):
            v, ir = s, None
            for _ in range(3):
                cand = perturb_numbers(s, rng)
                cand_ir = _compiled(cand["mission"])
                if cand_ir is not None:
                    v, ir = cand, cand_ir
                    break
            if reword:
                ir = ir if ir is not None else _compiled(s["mission"])
                v = reworded(v, ir, np.random.default_rng([seed, k, i]))
            yield dict(v, id=f"{s['id']}#aug{k}"), ir


def checked_variants(
    samples: Iterable[dict],
    fmt: str = "dsl",
    *,
    seed: int = 1,
    reword: bool = True,
    workers: int = 2,
    time_limit: float = 3.0,
    timeout: float | None = None,
) -> list[dict]:
    """One fresh variant of each sample (`augmented`, drawn with `seed`) that is a sample in its
    own right, for prompts that are scored (GRPO): its `ir` and `environment` are the variant
    mission's, and it is kept only where its reference answer still scores correct against
    them (`m3pdsl.lm.pool.score_many` with `time_limit`), so that its expected status holds.
    Its id is the sample's with `#aug1@{seed}`.
    A variant that no longer checks or whose reference no longer solves is dropped; its
    `metrics` (the reference's path length, for the length ratio) are not recomputed and are
    left out."""
    from m3pdsl.bench.generate import environment
    from m3pdsl.lm.pool import score_many
    from m3pdsl.lm.prompt import target

    cands = []
    for v, ir in _variants(list(samples), 2, seed, reword):
        ir = ir if ir is not None else _compiled(v["mission"])
        if ir is None:
            continue
        # the id carries the seed: variants of several seeds can share a prompts file, and
        # the rewards' cache is keyed by id
        cands.append(
            dict(
                v,
                id=f"{v['id']}@{seed}",
                ir=ir.model_dump_json(),
                environment=environment(ir),
                metrics={},
            )
        )
    if not cands:
        return []
    scores = score_many(
        [(v, target(v, fmt)) for v in cands],
        fmt,
        workers=workers,
        time_limit=time_limit,
        timeout=timeout,
    )
    return [v for v, sc in zip(cands, scores, strict=True) if sc["correct"]]


_NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?![\w.])")
COPY_HEADER = "NUMBERS:"


def number_copy_row(sample: dict) -> dict:
    """A copying exercise on a sample's instruction: the prompt is the instruction under
    `COPY_HEADER` (not the task's `INSTRUCTION:`, so the model knows which it is asked), the
    answer every number of the instruction in order, as written, one space apart (digits in
    names such as `box2` are not numbers). Why: what a tiny model trained from scratch fails at
    is copying the instruction's numbers (it learns the missions' shape and writes plausible
    numbers of its own); here every answer token is a copy, in the order a mission mostly
    copies them, which is the induction-style lookup the task needs."""
    numbers = _NUMBER.findall(sample["instruction"])
    return {
        "prompt": [{"role": "user", "content": f"{COPY_HEADER}\n{sample['instruction']}"}],
        "completion": [{"role": "assistant", "content": " ".join(numbers)}],
    }


def with_copy_rows(rows: list[dict], samples: list[dict], share: float, seed: int = 0) -> list:
    """`rows` (dataset rows of `samples`, one each) with a `share` of them, drawn with `seed`,
    replaced by the `number_copy_row` of their sample; prompt and completion only."""
    rng = random.Random(seed)
    out = []
    for r, s in zip(rows, samples, strict=True):
        if rng.random() < share:
            out.append(number_copy_row(s))
        else:
            out.append({"prompt": r["prompt"], "completion": r["completion"]})
    return out


__all__ = [
    "augmented",
    "checked_variants",
    "number_copy_row",
    "perturb_numbers",
    "reworded",
    "with_copy_rows",
]
