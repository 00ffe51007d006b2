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


def _compiles(mission: str) -> bool:
    from m3pdsl.compiler import compile_text
    from m3pdsl.diagnostics import MissionError

    try:
        compile_text(mission, "variant.m3p")
    except MissionError:
        return False
    return True


def augmented(samples: Iterable[dict], variants: int, seed: int = 0) -> list[dict]:
    """The samples, then `variants - 1` perturbed variants of each (round by round). A variant
    whose mission no longer checks (a polygon moved out of convexity, a box turned inside out)
    is drawn again, up to three times, else the original stands in for it."""
    base = list(samples)
    rng = random.Random(seed)
    out = list(base)
    for k in range(1, variants):
        for s in base:
            v = s
            for _ in range(3):
                cand = perturb_numbers(s, rng)
                if _compiles(cand["mission"]):
                    v = cand
                    break
            v = dict(v, id=f"{s['id']}#aug{k}")
            out.append(v)
    return out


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


__all__ = ["augmented", "number_copy_row", "perturb_numbers", "with_copy_rows"]
