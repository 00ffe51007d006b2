"""Language models that write missions: prompts, reading answers, scoring them against the bench,
a killable process pool for untrusted answers, and tiny models for CPU tests and demos.

`m3pdsl.lm.tiny` needs the `training` extra; the rest needs only the core install.
"""

from m3pdsl.lm.completion import Completion, parse_completion
from m3pdsl.lm.pool import KillablePool, score_many
from m3pdsl.lm.prompt import FORMATS, SYSTEM_PROMPTS, messages, target, user_message
from m3pdsl.lm.score import FAILURE_MODES, classify_failure, score_completion

__all__ = [
    "FAILURE_MODES",
    "FORMATS",
    "SYSTEM_PROMPTS",
    "Completion",
    "KillablePool",
    "classify_failure",
    "messages",
    "parse_completion",
    "score_completion",
    "score_many",
    "target",
    "user_message",
]
