"""Prompts and targets for language models that write missions (or paper-format programs).

The paper's system prompt asks for a `<think>...</think>` block with the planning rationale and a
`<code>...</code>` block with a complete program. The mission-language variant keeps that schema
and replaces the API handbook by a one-page sheet of the language. The user turn is the sample's
instruction and its environment (the paper's ENVIRONMENT block, as JSON).

`target(sample, fmt)` is the supervised answer: a short rationale written from the reference
mission, then the reference mission (`fmt="dsl"`) or the reference program (`fmt="python"`).
"""

from __future__ import annotations

import json
from typing import Literal

Format = Literal["dsl", "python"]
FORMATS: tuple[str, ...] = ("dsl", "python")

_SCHEMA = (
    "Your output must contain a <think>...</think> block that concisely explains the planning "
    "rationale, followed by a <code>...</code> block containing the complete {what}."
)

SYSTEM_PROMPT_PYTHON = "\n".join(
    [
        "You are an expert in multi-modal mixed-integer programming (MIP) for robotic planning.",
        "Read the natural-language mission instruction and the ENVIRONMENT block.",
        "Identify the correct modality and write a runnable Python program that solves the "
        "problem.",
        "You are provided with an API handbook containing MIP discretization functions.",
        "You may use the functions listed in the API handbook, as well as functions from the "
        "cvxpy package.",
        "Note that obstacle_map entries use the standard axis-aligned box form: "
        '{"lb": [...], "ub": [...], "style": ...}.',
        "",
        _SCHEMA.format(what="executable Python code"),
        "",
        "Follow the structure below:",
        "1. build object geometry or safe regions when the modality requires them,",
        "2. initialize decision variables,",
        "3. add constraints stage by stage,",
        "4. call the modality solver.",
        "",
        "Keep all arguments explicit, and write the complete executable Python code in the "
        "correct format.",
    ]
)

LANGUAGE_SHEET = """\
The m3p mission language, one statement per line:
  workspace [x0, x1] x [y0, y1]            (add x [z0, z1] in 3D)
  obstacle NAME = box (x0, y0) .. (x1, y1)  |  polygon [(x, y), (x, y), ...]
  object NAME = box ... | polygon [...]     (an object to grasp)
  point NAME free  |  point NAME = (x, y)   (a shared point, e.g. a rendezvous)
  agent NAME : uav { start (x, y)  goal (x, y) | goal POINT  pass left|right|above|below of OBST [times N]  circle OBST [times N] [cw|ccw]  STYLE then STYLE }
  agent NAME : arm { links [l1, l2, ...]  base (x, y) | base REF  target (x, y) | target REF  pass SIDE of OBST }
  agent NAME : biped { left (x, y)  right (x, y)  goal (x, y)  step_length L  [steps N] }
  agent NAME : fingers { object OBJ  count K  friction MU }
  agent NAME : gripper { object OBJ  links [l1, ...]  base (x, y)  friction MU }
  AGENT.QUANTITY = REF | (x, y)             (a coupling, e.g. arm.base = drone.goal)
  distance(REF, REF) <= D
  minimize [w *] smoothness(A, ...) + [w *] length(A) + steps(A) + goal_error(A) + deviation(A)
  maximize robustness(A)  |  satisfy
Every number must be the one the instruction gives."""

SYSTEM_PROMPT_DSL = "\n".join(
    [
        "You are an expert in multi-modal mixed-integer programming (MIP) for robotic planning.",
        "Read the natural-language mission instruction and the ENVIRONMENT block.",
        "Identify the correct modality and write the mission in the m3p mission language; the "
        "compiler turns it into a MIP and a solver plans it.",
        "",
        LANGUAGE_SHEET,
        "",
        _SCHEMA.format(what="mission"),
    ]
)

SYSTEM_PROMPTS = {"dsl": SYSTEM_PROMPT_DSL, "python": SYSTEM_PROMPT_PYTHON}


def _check_format(fmt: str) -> None:
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}: use one of {', '.join(FORMATS)}")


def user_message(sample: dict, environment: bool = True) -> str:
    """The instruction, then the environment as compact JSON (`environment=False` leaves it out:
    the instruction alone states every number)."""
    parts = [f"INSTRUCTION:\n{sample['instruction']}"]
    if environment:
        env = json.dumps(sample["environment"], separators=(",", ":"), sort_keys=True)
        parts.append(f"ENVIRONMENT:\n{env}")
    return "\n\n".join(parts)


def messages(
    sample: dict, fmt: Format = "dsl", *, environment: bool = True, system: str | None = None
) -> list[dict[str, str]]:
    """The chat turns (system, user) of one sample; `system` replaces the format's system
    prompt (an empty string drops the system turn)."""
    _check_format(fmt)
    sys_text = SYSTEM_PROMPTS[fmt] if system is None else system
    out = [{"role": "system", "content": sys_text}] if sys_text else []
    out.append({"role": "user", "content": user_message(sample, environment)})
    return out


def _rationale(sample: dict) -> str:
    """One or two sentences from the IR: the modalities, the couplings and what to minimize."""
    from m3pdsl.ir import models as ir

    m = ir.Mission.model_validate_json(sample["ir"])
    kinds: dict[str, list[str]] = {}
    for a in m.agents:
        kinds.setdefault(a.modality, []).append(a.name)
    who = ", ".join(
        f"{len(names)} {mod}{'s' if len(names) > 1 else ''} ({', '.join(names)})"
        for mod, names in kinds.items()
    )
    bits = [f"This is a {sample['family']} task with {who}"]
    bits.append(f"in a {m.workspace.dim}D workspace with {len(m.obstacles)} obstacles")
    if m.objects:
        bits.append(f"and the object {', '.join(o.name for o in m.objects)}")
    text = " ".join(bits) + "."
    styles = sum(len(ins.sequence) for a in m.agents for ins in getattr(a, "instructions", []))
    if styles:
        text += f" The agents must follow {styles} spatial instruction{'s' * (styles > 1)}."
    if m.couplings or m.points:
        text += " Shared points couple the agents."
    if m.objective is not None and m.objective.terms:
        measures = sorted({t.measure.value for t in m.objective.terms})
        text += f" I {m.objective.sense} {' and '.join(measures)}."
    return text


def target(sample: dict, fmt: Format = "dsl") -> str:
    """The supervised completion: `<think>rationale</think><code>reference</code>`."""
    _check_format(fmt)
    code = sample["mission"] if fmt == "dsl" else sample["reference_program"]
    return f"<think>\n{_rationale(sample)}\n</think>\n<code>\n{code.strip()}\n</code>"


__all__ = [
    "FORMATS",
    "LANGUAGE_SHEET",
    "SYSTEM_PROMPTS",
    "SYSTEM_PROMPT_DSL",
    "SYSTEM_PROMPT_PYTHON",
    "messages",
    "target",
    "user_message",
]
