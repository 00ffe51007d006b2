"""Number placeholders: the prompt's numbers as tokens, the answer's back as numbers."""

from __future__ import annotations

import pytest

from m3pdsl.lm.numbers import (
    MAX_PLACEHOLDERS,
    NUMBER_RE,
    PLACEHOLDER_TOKENS,
    SCHEMES,
    delexicalize,
    delexicalize_messages,
    encode_answer,
    relexicalize,
    scheme_of,
)


def test_numbers_become_placeholders_in_order_and_names_stay():
    text = (
        "`box1` spans (2.0, -1.37) to (2.55, 2.28); `uav2` starts at (-2, 0.3). "
        "The friction coefficient is 0.69. In 3D, l2 = 1.37."
    )
    for scheme in SCHEMES:
        out, table = delexicalize(text, scheme=scheme)
        assert table == ["2.0", "-1.37", "2.55", "2.28", "-2", "0.3", "0.69", "1.37"]
        # the sign belongs to the placeholder; names are as written
        assert out == (
            "`box1` spans (<N0>, <N1>) to (<N2>, <N3>); `uav2` starts at (<N4>, <N5>). "
            "The friction coefficient is <N6>. In 3D, l2 = <N7>."
        )
    # a second turn continues the table: by value, a value seen before is its old placeholder
    # (2.0 and 2 would share one); by occurrence, every number is a new one
    _, table = delexicalize(text, scheme="value")
    out2, table2 = delexicalize("then 0.3, -2.0 and 7.5", table, scheme="value")
    assert out2 == "then <N5>, <N4> and <N8>" and table2[-1] == "7.5"
    _, table = delexicalize(text)
    out2, table2 = delexicalize("then 0.3, -2.0 and 7.5", table)
    assert out2 == "then <N8>, <N9> and <N10>" and table2[8:] == ["0.3", "-2.0", "7.5"]
    # a minus after a name or a bracket is a subtraction, not a sign
    assert delexicalize("x-1.5 (2)-1.5")[1] == ["1.5", "2", "1.5"]
    assert delexicalize("x-1.5 (2)-1.5", scheme="value")[1] == ["1.5", "2"]


def test_a_repeated_value_is_written_as_the_occurrence_that_counts_up():
    """By occurrence, an answer's number that the prompt states twice becomes the occurrence
    that keeps its placeholders counting up by one; by value there is one to write."""
    prompt = "`a` from (1, 2) to (3, 4); `b` from (5, 6) to (3, 4). Region [-3, 3] x [-3, 3]."
    answer = (
        "<think>\n2 boxes\n</think>\n<code>\nworkspace [-3, 3] x [-3, 3]\n"
        "obstacle a = box (1, 2) .. (3, 4)\nobstacle b = box (5, 6) .. (3, 4)\n</code>"
    )
    text, table = delexicalize(prompt)
    assert text.endswith("Region [<N8>, <N9>] x [<N10>, <N11>].")
    enc = encode_answer(answer, table)
    assert enc.split("<code>")[1] == (
        "\nworkspace [<N8>, <N9>] x [<N10>, <N11>]\n"
        "obstacle a = box (<N0>, <N1>) .. (<N2>, <N3>)\n"
        "obstacle b = box (<N4>, <N5>) .. (<N6>, <N7>)\n</code>"
    )
    assert relexicalize(enc, table) == answer
    _, vtable = delexicalize(prompt, scheme="value")
    venc = encode_answer(answer, vtable)
    assert "[<N6>, <N2>] x [<N6>, <N2>]" in venc and "box (<N4>, <N5>) .. (<N2>, <N3>)" in venc
    assert relexicalize(venc, vtable) == answer
    # a number the prompt does not state stays literal and does not break the count
    enc = encode_answer("<code>(1, 2) 7.5 (3, 4)</code>", table)
    assert enc == "<code>(<N0>, <N1>) 7.5 (<N2>, <N3>)</code>"


def test_scheme_names():
    assert scheme_of(True) == "occurrence" and scheme_of(False) is None
    assert scheme_of("value") == "value" and scheme_of(None) is None
    with pytest.raises(ValueError, match="occurrence, value"):
        scheme_of("digits")


def test_only_user_turns_and_only_the_code_block():
    msgs = [{"role": "system", "content": "in 2D"}, {"role": "user", "content": "go to (1.5, 3)"}]
    out, table = delexicalize_messages(msgs)
    assert out[0] == msgs[0] and out[1]["content"] == "go to (<N0>, <N1>)"
    assert msgs[1]["content"] == "go to (1.5, 3)"  # the input is not changed
    answer = "<think>\n3 steps to 1.5\n</think>\n<code>\ngoal (1.5, 3)\nsteps 4\n</code>"
    enc = encode_answer(answer, table)
    assert enc == "<think>\n3 steps to 1.5\n</think>\n<code>\ngoal (<N0>, <N1>)\nsteps 4\n</code>"
    assert relexicalize(enc, table) == answer


def test_relexicalize_renders_integral_values_as_integers_and_keeps_unknown_indices():
    table = ["-3.0", "3.0", "0.25"]
    assert relexicalize("[<N0>, <N1>] x <N2>", table) == "[-3, 3] x 0.25"
    # an index the prompt does not have stays as written: the answer then fails to parse
    assert relexicalize("(<N2>, <N7>)", table) == "(0.25, <N7>)"
    assert relexicalize("(<N1>)", []) == "(<N1>)"


def test_the_table_is_capped_at_the_placeholder_tokens():
    text = " ".join(f"{i}.5" for i in range(MAX_PLACEHOLDERS + 5))
    out, table = delexicalize(text)
    assert len(table) == MAX_PLACEHOLDERS
    assert out.split()[-1] == f"{MAX_PLACEHOLDERS + 4}.5"
    assert out.split()[MAX_PLACEHOLDERS - 1] == PLACEHOLDER_TOKENS[-1]


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("fmt", ["dsl", "python"])
def test_every_corpus_answer_comes_back(small_bench, fmt, scheme):
    """Encoding a reference answer and relexicalizing it gives the answer back (the mission
    language writes integral numbers as integers, so its text is the same; a program's numbers
    have the same values), and every number of a mission is one the instruction states."""
    from m3pdsl.bench.oracle import load_samples
    from m3pdsl.lm.prompt import messages, target

    for s in load_samples(small_bench, "grpo"):
        _, table = delexicalize_messages(messages(s, fmt, environment=False, system=""), scheme)
        ref = target(s, fmt)
        enc = encode_answer(ref, table)
        back = relexicalize(enc, table)
        if fmt == "dsl":
            assert back == ref, s["id"]
            assert not NUMBER_RE.findall(enc.split("<code>")[1]), s["id"]
        else:
            values = [float(x) for x in NUMBER_RE.findall(back)]
            assert values == [float(x) for x in NUMBER_RE.findall(ref)], s["id"]
