"""Answer generators: one interface over a local model, an OpenAI-compatible endpoint and the oracle.

`generate(prompts)` takes chat turn lists (`m3pdsl.lm.prompt.messages`) and returns one answer
text each; `complete(prompts)` returns `Answer`s that also keep how the answer ended, how many
calls it took and whether a requested grammar was honoured. Every generator follows the paper's
baseline protocol (appendix "Baselines Setup Detail"): an answer with a missing or malformed
`<think>`/`<code>` block is asked for once more (with another sampling seed), and the second
answer is the one scored.

- `TransformersGenerator(path)`: a Hugging Face model folder, or a PEFT (LoRA) adapter folder
  whose `adapter_config.json` names a base model; chat template, batched generation with left
  padding, stops at EOS. With `grammar=True` it decodes one answer at a time under the answer
  grammar (llguidance token masks), as the loopback server does.
- `OpenAIGenerator(base_url, model)`: plain HTTP (`urllib`) to `/v1/chat/completions`, requests
  in parallel. With `grammar=True` the answer grammar goes in vLLM's `structured_outputs` field.
- `OracleGenerator(fmt)`: the reference answer of each sample (the ceiling: 100% SR).

A model folder that is missing or cannot be loaded, or an endpoint that cannot be reached, raises
`GeneratorError` with a one-line message naming it.
"""

from __future__ import annotations

import inspect
import json
import os
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from m3pdsl.evaluate.grammar import TAGS, answer_conforms, answer_grammar
from m3pdsl.lm.completion import parse_completion
from m3pdsl.lm.numbers import (
    PLACEHOLDER_TOKENS,
    delexicalize_messages,
    placeholder_scheme,
    relexicalize,
)

Messages = list[dict[str, str]]

# The retry's seed is the first's plus this (another draw, still reproducible).
RETRY_SEED_STEP = 1_000_003


class GeneratorError(RuntimeError):
    """A model or endpoint that cannot be used; the message is one line naming it."""


@dataclass
class Answer:
    text: str
    finish_reason: str | None = None  # "stop" (EOS), "length" (token limit), None (unknown)
    attempts: int = 1
    grammar_ignored: bool | None = None  # None: no grammar was requested
    error: str | None = None  # the generation failed (the answer is then empty)
    time_s: float = 0.0
    prompt_tokens: int | None = None
    completion_tokens: int | None = None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def needs_retry(text: str) -> bool:
    """The paper's parse failure: the `<think>`/`<code>` schema is missing or malformed."""
    return not parse_completion(text).format_ok


class Generator:
    """The shared settings and the retry protocol; subclasses implement `_complete`."""

    name = "generator"
    grammar = False

    def __init__(
        self,
        *,
        max_new_tokens: int = 2048,
        temperature: float = 0.0,
        top_p: float = 1.0,
        seed: int = 0,
        retries: int = 1,
        batch_size: int = 8,
    ) -> None:
        if max_new_tokens < 1:
            raise ValueError(f"max_new_tokens must be at least 1, got {max_new_tokens}")
        if temperature < 0:
            raise ValueError(f"temperature must be at least 0, got {temperature}")
        self.max_new_tokens = max_new_tokens
        self.temperature = temperature
        self.top_p = top_p
        self.seed = seed
        self.retries = retries
        self.batch_size = batch_size

    def _complete(
        self, prompts: list[Messages], samples: list[dict] | None, seed: int
    ) -> list[Answer]:
        raise NotImplementedError

    def complete(self, prompts: list[Messages], samples: list[dict] | None = None) -> list[Answer]:
        """Answers in order; those that fail to parse asked for again (`retries` times)."""
        answers = self._complete(prompts, samples, self.seed)
        for attempt in range(1, self.retries + 1):
            todo = [i for i, a in enumerate(answers) if needs_retry(a.text)]
            if not todo:
                break
            again = self._complete(
                [prompts[i] for i in todo],
                None if samples is None else [samples[i] for i in todo],
                self.seed + attempt * RETRY_SEED_STEP,
            )
            for i, a in zip(todo, again, strict=True):
                a.attempts = answers[i].attempts + 1
                a.time_s += answers[i].time_s
                answers[i] = a
        if self.grammar:
            for a in answers:
                if a.error is None:
                    a.grammar_ignored = not answer_conforms(a.text, a.finish_reason == "length")
        return answers

    def generate(self, prompts: list[Messages], samples: list[dict] | None = None) -> list[str]:
        return [a.text for a in self.complete(prompts, samples)]

    def describe(self) -> dict[str, Any]:
        return {
            "generator": self.name,
            "max_new_tokens": self.max_new_tokens,
            "temperature": self.temperature,
            "top_p": self.top_p,
            "seed": self.seed,
            "retries": self.retries,
            "grammar": self.grammar,
        }

    def close(self) -> None:
        """Release what the generator holds (nothing by default)."""


class OracleGenerator(Generator):
    """The reference answer (`m3pdsl.lm.prompt.target`) of each sample."""

    name = "oracle"

    def __init__(self, fmt: str = "dsl", **kwargs) -> None:
        super().__init__(**kwargs)
        from m3pdsl.lm.prompt import _check_format

        _check_format(fmt)
        self.fmt = fmt

    def _complete(self, prompts, samples, seed):
        from m3pdsl.lm.prompt import target

        if samples is None or len(samples) != len(prompts):
            raise ValueError("the oracle needs the sample of every prompt")
        return [Answer(target(s, self.fmt), "stop") for s in samples]

    def describe(self):
        return {"generator": self.name, "format": self.fmt}


# ---------------------------------------------------------------------------------------------
# Local models


def _is_model_dir(p: Path) -> bool:
    return (p / "config.json").is_file() or (p / "adapter_config.json").is_file()


class LocalModel:
    """A causal LM and its tokenizer loaded from a folder (HF format, or a PEFT adapter on a
    base model), with batched generation and one-at-a-time constrained generation."""

    def __init__(self, path: str | os.PathLike, device: str = "cpu") -> None:
        p = Path(path)
        if not p.is_dir():
            raise GeneratorError(f"cannot read model {path}: no such folder")
        if not _is_model_dir(p):
            raise GeneratorError(
                f"cannot read model {path}: no config.json or adapter_config.json in it"
            )
        self.path = str(p)
        self.device = device
        try:
            self.model, self.tokenizer, self.base = self._load(p)
        except GeneratorError:
            raise
        except Exception as err:  # transformers/peft raise many kinds; the user needs one line
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise GeneratorError(f"cannot load model {path}: {first}") from None
        self._setup()

    @classmethod
    def from_model(cls, model, tokenizer, name: str = "<in memory>") -> LocalModel:
        """Wrap a model and tokenizer already in memory (a training loop's, say)."""
        self = cls.__new__(cls)
        self.path, self.device, self.base = name, str(model.device), None
        self.model, self.tokenizer = model, tokenizer
        self._setup()
        return self

    def _setup(self) -> None:
        path = self.path
        self.model.eval()
        tok = self.tokenizer
        if tok.pad_token_id is None:
            tok.pad_token = tok.eos_token
        eos = self.model.generation_config.eos_token_id
        eos = eos if isinstance(eos, list) else [eos] if eos is not None else []
        self.eos_ids = sorted({*eos, *([tok.eos_token_id] if tok.eos_token_id is not None else [])})
        if not self.eos_ids:
            raise GeneratorError(f"model {path} has no end-of-sequence token")
        if not getattr(tok, "chat_template", None):
            raise GeneratorError(f"model {path}: its tokenizer has no chat template")
        self._lltok = None
        self.placeholder_scheme = placeholder_scheme(tok)
        self.placeholders = self.placeholder_scheme is not None

    def _load(self, p: Path):
        import torch
        from transformers import AutoModelForCausalLM, AutoTokenizer

        adapter = p / "adapter_config.json"
        if not adapter.is_file():
            tok = AutoTokenizer.from_pretrained(p)
            model = AutoModelForCausalLM.from_pretrained(p, dtype=torch.float32)
            return model.to(self.device), tok, None
        from peft import PeftModel

        cfg = json.loads(adapter.read_text())
        base = cfg.get("base_model_name_or_path")
        if not base:
            raise GeneratorError(f"adapter {p} names no base model (base_model_name_or_path)")
        if not Path(base).is_absolute() and (p / base).is_dir():
            base = str(p / base)
        try:
            model = AutoModelForCausalLM.from_pretrained(base, dtype=torch.float32)
        except OSError as err:
            raise GeneratorError(
                f"adapter {p} names base model {base}, which cannot be loaded: "
                f"{str(err).splitlines()[0] if str(err) else type(err).__name__}"
            ) from None
        has_tok = (p / "tokenizer_config.json").is_file() or (p / "tokenizer.json").is_file()
        tok = AutoTokenizer.from_pretrained(p if has_tok else base)
        model = PeftModel.from_pretrained(model, p).merge_and_unload()
        return model.to(self.device), tok, base

    # prompts -----------------------------------------------------------------------------

    def prompt_ids(self, messages: Messages) -> tuple[list[int], list[str]]:
        """The prompt's token ids and its number table: for a model that writes number
        placeholders (`m3pdsl.lm.numbers`) the user turns' numbers become placeholders, and
        `decode` with the table puts them back in the answer; otherwise the table is empty."""
        table: list[str] = []
        if self.placeholders:
            messages, table = delexicalize_messages(messages, self.placeholder_scheme)
        text = self.tokenizer.apply_chat_template(
            messages, add_generation_prompt=True, tokenize=False
        )
        return list(self.tokenizer(text, add_special_tokens=False)["input_ids"]), table

    def decode(self, ids: list[int], table: list[str] | None = None) -> str:
        return relexicalize(self.tokenizer.decode(ids, skip_special_tokens=True), table or [])

    # unconstrained, batched --------------------------------------------------------------

    def generate_batch(
        self,
        prompts: list[list[int]],
        max_new_tokens: int,
        temperature: float = 0.0,
        top_p: float = 1.0,
        seed: int | None = 0,
        tables: list[list[str]] | None = None,
        top_k: int = 0,
        min_p: float | None = None,
    ) -> list[tuple[list[int], str]]:
        """(completion ids, finish reason) per prompt; left padding, stops at EOS. For a model
        that writes number placeholders, `tables` (each prompt's, from `prompt_ids`) keeps a
        prompt's answer to the placeholders its prompt has: one the prompt lacks stands for no
        number, so it is never sampled (as a grammar masks what cannot parse). `top_k` (0: off)
        and `min_p` (None: off) filter sampling as in transformers' `generate`."""
        import torch

        pad = self.tokenizer.pad_token_id
        width = max(len(p) for p in prompts)
        ids = torch.full((len(prompts), width), pad, dtype=torch.long)
        mask = torch.zeros((len(prompts), width), dtype=torch.long)
        for i, p in enumerate(prompts):
            ids[i, width - len(p) :] = torch.tensor(p, dtype=torch.long)
            mask[i, width - len(p) :] = 1
        kwargs: dict[str, Any] = {"do_sample": temperature > 0}
        if temperature > 0:
            kwargs.update(temperature=temperature, top_p=top_p, top_k=top_k)
            if min_p:
                kwargs["min_p"] = min_p
        else:
            kwargs.update(temperature=None, top_p=None, top_k=None)
        if seed is not None:
            torch.manual_seed(seed)
        if self.placeholders and tables is not None:
            kwargs["logits_processor"] = [self._placeholder_mask([len(t) for t in tables])]
        with torch.no_grad():
            out = self.model.generate(
                input_ids=ids.to(self.device),
                attention_mask=mask.to(self.device),
                max_new_tokens=max_new_tokens,
                pad_token_id=pad,
                eos_token_id=self.eos_ids,
                **kwargs,
            )
        results = []
        for row in out[:, width:].tolist():
            cut = next((j for j, t in enumerate(row) if t in self.eos_ids), None)
            results.append((row, "length") if cut is None else (row[:cut], "stop"))
        return results

    def _placeholder_mask(self, counts: list[int]):
        """A logits processor that bans, in row i, the placeholders from `counts[i]` on."""
        import torch
        from transformers import LogitsProcessor

        ids = self.tokenizer.convert_tokens_to_ids(list(PLACEHOLDER_TOKENS))
        vocab = self.model.get_output_embeddings().weight.shape[0]
        banned = torch.zeros((len(counts), vocab), dtype=torch.bool)
        for i, n in enumerate(counts):
            banned[i, ids[n:]] = True

        class _Mask(LogitsProcessor):
            def __call__(self, input_ids, scores):
                return scores.masked_fill(banned[:, : scores.shape[1]].to(scores.device), -1e9)

        return _Mask()

    # constrained, one at a time ----------------------------------------------------------

    def ll_tokenizer(self):
        if self._lltok is None:
            import llguidance.hf

            n_vocab = max(self.model.get_output_embeddings().weight.shape[0], len(self.tokenizer))
            self._lltok = llguidance.hf.from_tokenizer(
                self.tokenizer, n_vocab=n_vocab, eos_token=self.eos_ids[0]
            )
        return self._lltok

    def matcher(self, grammar: str):
        """An llguidance matcher for `grammar` (Lark or GBNF, as vLLM's `grammar` field takes);
        ValueError with llguidance's message when the grammar does not compile."""
        import llguidance

        try:
            serialized = _serialized_grammar(grammar)
        except ValueError as err:
            raise ValueError(f"grammar error: {err}") from None
        m = llguidance.LLMatcher(self.ll_tokenizer(), serialized, log_level=0)
        if m.is_error():
            raise ValueError(f"grammar error: {m.get_error()}")
        return m

    def generate_one(
        self,
        prompt: list[int],
        max_new_tokens: int,
        temperature: float = 0.0,
        top_p: float = 1.0,
        seed: int | None = 0,
        matcher=None,
    ) -> tuple[list[int], str]:
        """Token by token with a KV cache; with a `matcher`, every step's logits are masked to
        the tokens the grammar allows (EOS only where the grammar may end)."""
        import torch

        gen = torch.Generator().manual_seed(seed) if seed is not None else None
        bitmask = None
        if matcher is not None:
            from llguidance.torch import allocate_token_bitmask

            bitmask = allocate_token_bitmask(1, self.ll_tokenizer().vocab_size)
        inp = torch.tensor([prompt], dtype=torch.long, device=self.device)
        past, out_ids, finish = None, [], "length"
        key = self._cache_kw()
        with torch.no_grad():
            for _ in range(max_new_tokens):
                out = self.model(input_ids=inp, use_cache=True, **{key: past})
                past = getattr(out, key)
                logits = out.logits[0, -1, :].float().cpu()
                if matcher is not None:
                    _mask_logits(matcher, bitmask, logits)
                tok = _sample(logits, temperature, top_p, gen)
                if tok in self.eos_ids:
                    finish = "stop"
                    break
                out_ids.append(tok)
                if matcher is not None and not matcher.consume_token(tok):
                    finish = "stop"  # cannot happen with a mask; stop rather than run on
                    break
                inp = torch.tensor([[tok]], dtype=torch.long, device=self.device)
        return out_ids, finish

    def _cache_kw(self) -> str:
        # transformers 5.x renamed `past_key_values` to `cache` (the old name warns)
        params = inspect.signature(self.model.forward).parameters
        return "cache" if "cache" in params else "past_key_values"


@lru_cache(maxsize=32)
def _serialized_grammar(grammar: str) -> str:
    import llguidance

    # what vLLM's guidance backend does with `structured_outputs.grammar`
    return llguidance.grammar_from("grammar", grammar)


def _mask_logits(matcher, bitmask, logits) -> None:
    import torch
    from llguidance.torch import fill_next_token_bitmask

    fill_next_token_bitmask(matcher, bitmask, 0)
    shifts = torch.arange(32, dtype=torch.int32)
    allowed = ((bitmask[0].unsqueeze(1) >> shifts) & 1).flatten().bool()
    n = logits.shape[0]
    if allowed.shape[0] < n:
        allowed = torch.cat([allowed, torch.zeros(n - allowed.shape[0], dtype=torch.bool)])
    logits.masked_fill_(~allowed[:n], float("-inf"))


def _sample(logits, temperature: float, top_p: float, gen) -> int:
    import torch

    if temperature <= 0:
        return int(torch.argmax(logits))
    probs = torch.softmax(logits / temperature, dim=-1)
    if top_p < 1.0:
        sorted_p, order = torch.sort(probs, descending=True)
        keep = torch.cumsum(sorted_p, 0) - sorted_p < top_p
        keep[0] = True
        probs = torch.zeros_like(probs).scatter(0, order[keep], sorted_p[keep])
    return int(torch.multinomial(probs, 1, generator=gen))


class TransformersGenerator(Generator):
    """A local model folder (HF format or a PEFT adapter), generating on the CPU (or `device`)."""

    name = "transformers"

    def __init__(
        self,
        path: str | os.PathLike | LocalModel,
        *,
        grammar: bool = False,
        device: str = "cpu",
        **kwargs,
    ) -> None:
        kwargs.setdefault("batch_size", 4)
        super().__init__(**kwargs)
        self.lm = path if isinstance(path, LocalModel) else LocalModel(path, device)
        self.grammar = grammar
        self._grammar_text: str | None = None
        if grammar and self.lm.placeholders:
            raise GeneratorError(
                f"model {self.lm.path} writes number placeholders (<N0>, ...), which the "
                "answer grammar does not allow: evaluate it without --grammar"
            )
        if grammar:
            try:
                import llguidance  # noqa: F401
            except ImportError:
                raise GeneratorError(
                    "--grammar needs llguidance (pip install llguidance)"
                ) from None

    def _matcher(self):
        if self._grammar_text is None:
            special = tuple(TAGS)
            while True:
                text = answer_grammar(special)
                try:
                    self.lm.matcher(text)
                except ValueError as err:
                    fewer = drop_unknown_special(special, str(err))
                    if fewer is None:
                        raise
                    special = fewer
                    continue
                self._grammar_text = text
                break
        return self.lm.matcher(self._grammar_text)

    def _complete(self, prompts, samples, seed):
        encoded = [self.lm.prompt_ids(m) for m in prompts]
        ids = [p for p, _ in encoded]
        t0 = time.perf_counter()
        if self.grammar:
            outs = [
                self.lm.generate_one(
                    p,
                    self.max_new_tokens,
                    self.temperature,
                    self.top_p,
                    seed + i,
                    matcher=self._matcher(),
                )
                for i, p in enumerate(ids)
            ]
        else:
            outs = []
            for start in range(0, len(ids), self.batch_size):
                chunk = ids[start : start + self.batch_size]
                outs += self.lm.generate_batch(
                    chunk,
                    self.max_new_tokens,
                    self.temperature,
                    self.top_p,
                    seed + start,
                    tables=[t for _, t in encoded[start : start + self.batch_size]],
                )
        each = (time.perf_counter() - t0) / max(1, len(ids))
        return [
            Answer(
                self.lm.decode(o, table),
                finish,
                time_s=each,
                prompt_tokens=len(p),
                completion_tokens=len(o),
            )
            for (p, table), (o, finish) in zip(encoded, outs, strict=True)
        ]

    def describe(self):
        return super().describe() | {"model": self.lm.path, "base_model": self.lm.base}


def drop_unknown_special(special: tuple[str, ...], error: str) -> tuple[str, ...] | None:
    """The tags without the one llguidance's error calls an unknown special token (None when
    the error is another one)."""
    import re

    m = re.search(r'unknown special token: "?(<[^">]*>)', error)
    if m is None or m.group(1) not in special:
        return None
    return tuple(t for t in special if t != m.group(1))


# ---------------------------------------------------------------------------------------------
# OpenAI-compatible endpoints


class HTTPStatusError(GeneratorError):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(f"HTTP {status}: {message}")
        self.status = status
        self.message = message


def _error_message(body: bytes) -> str:
    try:
        obj = json.loads(body)
    except ValueError:
        return body.decode("utf-8", "replace").strip()[:500]
    err = obj.get("error", obj) if isinstance(obj, dict) else obj
    if isinstance(err, dict):
        return str(err.get("message") or err)[:2000]
    return str(err)[:2000]


class OpenAIGenerator(Generator):
    """An OpenAI-compatible chat endpoint (vLLM, this project's server, a hosted API).

    `grammar=True` sends the answer grammar as vLLM reads it today: the request body's
    `structured_outputs: {"grammar": ...}` (vLLM docs, "Structured Outputs": the `guided_grammar`
    field was removed in v0.12.0 and maps to `{"structured_outputs": {"grammar": ...}}`,
    https://docs.vllm.ai/en/latest/features/structured_outputs/ ; servers accept unknown
    fields, so an old field, or a server without structured outputs, drops the grammar without
    an error). Each answer is therefore checked against the grammar and flagged
    `grammar_ignored` when it could not have been decoded under it.
    """

    name = "openai"

    def __init__(
        self,
        base_url: str,
        model: str | None = None,
        api_key: str | None = None,
        *,
        grammar: bool = False,
        concurrency: int = 4,
        request_timeout: float = 600.0,
        **kwargs,
    ) -> None:
        kwargs.setdefault("batch_size", 16)
        super().__init__(**kwargs)
        url = base_url.rstrip("/")
        for suffix in ("/chat/completions", "/v1"):
            if url.endswith(suffix):
                url = url[: -len(suffix)]
        self.base_url = url
        self.api_key = api_key
        self.grammar = grammar
        self.concurrency = max(1, concurrency)
        self.request_timeout = request_timeout
        self.special = tuple(TAGS)
        listed = self.models()
        if model is None:
            if not listed:
                raise GeneratorError(f"{self.base_url}/v1/models lists no model: name one")
            model = listed[0]
        self.model = model

    def _request(self, method: str, path: str, body: dict | None = None, timeout=None) -> dict:
        url = f"{self.base_url}{path}"
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(url, data=data, method=method)
        req.add_header("Content-Type", "application/json")
        if self.api_key:
            req.add_header("Authorization", f"Bearer {self.api_key}")
        try:
            with urllib.request.urlopen(req, timeout=timeout or self.request_timeout) as resp:
                return json.loads(resp.read())
        except urllib.error.HTTPError as err:
            raise HTTPStatusError(err.code, _error_message(err.read())) from None
        except urllib.error.URLError as err:
            raise GeneratorError(f"cannot reach {url}: {err.reason}") from None
        except (TimeoutError, ConnectionError, OSError) as err:
            raise GeneratorError(f"cannot reach {url}: {err}") from None
        except ValueError:
            raise GeneratorError(f"{url} did not answer JSON") from None

    def models(self) -> list[str]:
        """The served model names (`GET /v1/models`); also the reachability check."""
        obj = self._request("GET", "/v1/models", timeout=30)
        return [m.get("id") for m in obj.get("data", []) if isinstance(m, dict) and m.get("id")]

    def _body(self, messages: Messages, seed: int) -> dict[str, Any]:
        body: dict[str, Any] = {
            "model": self.model,
            "messages": messages,
            "max_tokens": self.max_new_tokens,
            "temperature": self.temperature,
            "top_p": self.top_p,
            "seed": seed,
            "n": 1,
        }
        if self.grammar:
            body["structured_outputs"] = {"grammar": answer_grammar(self.special)}
        return body

    def _one(self, messages: Messages, seed: int) -> Answer:
        t0 = time.perf_counter()
        last = ""
        for attempt in range(3):
            try:
                obj = self._request("POST", "/v1/chat/completions", self._body(messages, seed))
                return _answer(obj, time.perf_counter() - t0)
            except HTTPStatusError as err:
                fewer = drop_unknown_special(self.special, err.message) if self.grammar else None
                if fewer is not None:
                    self.special = fewer  # the tokenizer lacks that tag as a token
                    continue
                last = str(err)
                if err.status < 500 and err.status != 429:
                    break
            except GeneratorError as err:
                last = str(err)
            time.sleep(min(8.0, 1.0 * 2**attempt))
        return Answer("", None, error=last, time_s=time.perf_counter() - t0)

    def _complete(self, prompts, samples, seed):
        if self.concurrency == 1 or len(prompts) == 1:
            return [self._one(m, seed + i) for i, m in enumerate(prompts)]
        with ThreadPoolExecutor(self.concurrency) as ex:
            return list(ex.map(self._one, prompts, [seed + i for i in range(len(prompts))]))

    def describe(self):
        return super().describe() | {"endpoint": self.base_url, "model": self.model}


def _answer(obj: dict, time_s: float) -> Answer:
    try:
        choice = obj["choices"][0]
        msg = choice.get("message") or {}
    except (KeyError, IndexError, TypeError):
        return Answer("", None, error=f"unexpected response: {str(obj)[:300]}", time_s=time_s)
    text = msg.get("content") or ""
    # a reasoning parser (vLLM --reasoning-parser) moves the think block out of the content
    reasoning = msg.get("reasoning_content") or msg.get("reasoning")
    if reasoning and "<think>" not in text:
        text = f"<think>\n{reasoning.strip()}\n</think>\n{text.lstrip()}"
    usage = obj.get("usage") or {}
    return Answer(
        text,
        choice.get("finish_reason"),
        time_s=time_s,
        prompt_tokens=usage.get("prompt_tokens"),
        completion_tokens=usage.get("completion_tokens"),
    )


def make_generator(model: str, fmt: str = "dsl", **kwargs) -> Generator:
    """`oracle`, an `http(s)://` endpoint, or a model folder (see the module docstring). The
    keyword arguments are the generators' (`api_key`, `served_model`, `grammar` are used only
    where they apply)."""
    kwargs = {k: v for k, v in kwargs.items() if v is not None}  # None: the default
    api_key = kwargs.pop("api_key", None)
    served = kwargs.pop("served_model", None)
    grammar = kwargs.pop("grammar", False)
    if grammar and fmt != "dsl":
        raise GeneratorError("--grammar constrains missions: it needs --format dsl")
    if model == "oracle":
        kwargs.pop("concurrency", None)
        return OracleGenerator(fmt, **kwargs)
    if model.startswith(("http://", "https://")):
        return OpenAIGenerator(model, served, api_key, grammar=grammar, **kwargs)
    kwargs.pop("concurrency", None)
    return TransformersGenerator(model, grammar=grammar, **kwargs)


__all__ = [
    "Answer",
    "Generator",
    "GeneratorError",
    "LocalModel",
    "OpenAIGenerator",
    "OracleGenerator",
    "TransformersGenerator",
    "make_generator",
    "needs_retry",
]
