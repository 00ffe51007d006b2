"""`m3p compare` on mutated results files: a one-line usage error (exit 2) or a comparison
(exit 0), never a traceback, and with `--json` strict JSON."""

from __future__ import annotations

import copy
import json
import random

import pytest

from m3pdsl.cli import main
from m3pdsl.evaluate.metrics import compute_metrics

FAMILIES = (("uav", "single"), ("ik", "single"), ("uav+ik", "multi"))
STRANGE = [
    None,
    True,
    False,
    0,
    -1,
    1.5,
    1e308,
    -1e308,
    10**400,
    float("nan"),
    float("inf"),
    "",
    "x",
    "uav",
    [],
    {},
    [None],
    {"sr": None},
    "9" * 5000,
]


def _record(i: int, fam: str, modal: str, ok: bool) -> dict:
    return {
        "id": f"{fam}-{i}",
        "family": fam,
        "modal": modal,
        "expected": "solved",
        "api": 1.0,
        "exec": True,
        "correct": ok,
        "format": True,
        "traj_ok": ok,
        "semantic_ok": True,
        "collision_free": True,
        "path_length_ratio": None,
        "failure": None if ok else "semantic",
    }


def _doc(rng: random.Random, runs: int) -> dict:
    out = []
    for _ in range(runs):
        recs = [
            _record(i, fam, modal, rng.random() < 0.5) for i in range(4) for fam, modal in FAMILIES
        ]
        out.append({"metrics": compute_metrics(recs), "records": recs})
    doc = {"config": {"generator": "fuzz"}, "metrics": out[0]["metrics"]}
    doc["records"] = out[0]["records"]
    if runs > 1:
        doc["runs"] = out
    return doc


def _paths(x, prefix=()):
    yield prefix
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _paths(v, (*prefix, i))


def _mutate_tree(doc, rng: random.Random):
    doc = copy.deepcopy(doc)
    for _ in range(rng.randint(1, 3)):
        paths = list(_paths(doc))
        path = rng.choice(paths)
        if not path:
            doc = rng.choice([*STRANGE, [doc], {"runs": doc}])
            continue
        parent = doc
        try:
            for k in path[:-1]:
                parent = parent[k]
        except (KeyError, IndexError, TypeError):
            continue
        key = path[-1]
        how = rng.random()
        if how < 0.6:
            parent[key] = copy.deepcopy(rng.choice(STRANGE))
        elif how < 0.8:
            del parent[key]
        elif isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
        else:
            parent[rng.choice(("runs", "metrics", "records", "sr", "id", "correct"))] = (
                copy.deepcopy(parent[key])
            )
    return doc


def _mutate_text(text: str, rng: random.Random) -> bytes:
    data = text.encode()
    how = rng.randrange(9)
    if how == 0:
        return data[: rng.randrange(len(data) + 1)]
    if how == 1:
        i = rng.randrange(len(data) + 1)
        return data[:i] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 8))) + data[i:]
    if how == 2:
        return b""
    if how == 3:  # one JSON object per line, as a JSONL writer would
        doc = json.loads(text)
        recs = doc.get("records", []) if isinstance(doc, dict) else []
        return "\n".join(json.dumps(r) for r in recs).encode()
    if how == 4:
        return b"[" * 100_000 + b"]" * 100_000
    if how == 5:
        return b"\xef\xbb\xbf" + data
    if how == 6:
        return data.replace(b"true", b"NaN", rng.randint(1, 3))
    if how == 7:
        return data.replace(b"1.0", b"1" + b"0" * 400, 1)
    return b"\xff\xfe" + data


def _check(tmp_path, a: bytes, b: bytes, extra: list[str], capsys) -> None:
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_bytes(a)
    pb.write_bytes(b)
    rc = main(["compare", str(pa), str(pb), *extra])
    out, err = capsys.readouterr()
    assert rc in (0, 2), (rc, err)
    if rc == 2:
        assert err.startswith("m3p: ") and err.count("\n") == 1, err
    elif "--json" in extra:
        json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in the output"))


SCOPES = (["--scope", "all"], ["--scope", "multi_modal"], [])


def test_compare_survives_mutated_results(tmp_path, capsys):
    rng = random.Random(31)
    for _ in range(300):
        base_a, base_b = _doc(rng, rng.choice((1, 3))), _doc(rng, rng.choice((1, 2)))
        a = _mutate_tree(base_a, rng) if rng.random() < 0.8 else base_a
        b = _mutate_tree(base_b, rng) if rng.random() < 0.5 else base_b
        ta = json.dumps(a, allow_nan=True)
        tb = json.dumps(b, allow_nan=True)
        ba = _mutate_text(ta, rng) if rng.random() < 0.3 else ta.encode()
        bb = tb.encode()
        if rng.random() < 0.5:
            ba, bb = bb, ba
        extra = rng.choice(SCOPES) + (["--json"] if rng.random() < 0.5 else [])
        _check(tmp_path, ba, bb, extra, capsys)


@pytest.mark.parametrize(
    "bad",
    [
        b"",
        b"null",
        b"[]",
        b"NaN",
        b'{"metrics": {}, "records": []}',
        b'{"metrics": {"single_modal": {"sr": NaN}}, "records": []}',
        b'{"runs": [1, 2]}',
        b'{"runs": [{"metrics": 3, "records": [4]}]}',
        b"[" * 100_000,
        b'{"metrics": {"single_modal": {"sr": ' + b"1" * 5000 + b'}}, "records": []}',
        b'{"id": "uav-0", "correct": true}\n{"id": "uav-1", "correct": false}\n',
    ],
)
def test_compare_refuses_bad_documents_in_one_line(tmp_path, capsys, bad):
    good = json.dumps(_doc(random.Random(0), 2)).encode()
    _check(tmp_path, bad, good, [], capsys)
    pa = tmp_path / "a.json"
    pa.write_bytes(bad)
    assert main(["compare", str(pa), str(tmp_path / "b.json")]) == 2


def test_compare_of_huge_and_nan_figures_is_refused(tmp_path, capsys):
    doc = _doc(random.Random(1), 3)
    for value in (float("nan"), 1e308, 10**400, -5.0, "50"):
        bad = copy.deepcopy(doc)
        bad["runs"][1]["metrics"]["single_modal"]["sr"] = value
        text = json.dumps(bad)
        _check(tmp_path, text.encode(), json.dumps(doc).encode(), ["--json"], capsys)
        assert main(["compare", str(tmp_path / "a.json"), str(tmp_path / "b.json")]) == 2
        assert "sr" in capsys.readouterr().err
