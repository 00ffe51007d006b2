"""A small OpenAI-compatible server for a local model, with vLLM's grammar field honoured.

It lets the harness's HTTP path (`OpenAIGenerator`) run end to end without vLLM or a GPU, on the
same models `TransformersGenerator` loads (an HF folder or a PEFT adapter), and it is the place
where constrained decoding is exercised on the CPU. Standard library only (`http.server`).

Routes: `GET /v1/models`; `POST /v1/chat/completions` with `messages`, `max_tokens` (or
`max_completion_tokens`), `temperature`, `top_p`, `seed` and `n=1`, answered in the OpenAI shape
(`choices[0].message.content`, `finish_reason` "stop" or "length", `usage`). `stream` is refused.

Grammar: `structured_outputs: {"grammar": G}` (the field current vLLM reads) is compiled as
vLLM's guidance backend compiles it (`llguidance.grammar_from("grammar", G)`: Lark in the
llguidance dialect, or GBNF) and every decoding step is masked to the tokens the grammar allows
(`LLMatcher` + `fill_next_token_bitmask`). A grammar that does not compile is a 400 with
llguidance's message (an unknown special token included). The legacy `guided_grammar` field is
ignored, as current vLLM ignores it; `honour_grammar=False` (`--ignore-grammar`) ignores
`structured_outputs` too, standing in for a server without structured outputs.

Limits (every request outside them is answered 4xx with a JSON error naming the limit, and the
server goes on): a body needs a `Content-Length` (411 without one, 400 when it is not a
non-negative integer), of at most `MAX_BODY_BYTES` (413; a refused body is never read, and the
connection is closed); the body is JSON without NaN or Infinity, nested at most as deep as the
parser allows (400, not a dropped connection); the prompt at most `max_prompt_tokens` tokens
(400 naming the limit, checked before any generation: a long prompt does not hold the model);
`max_tokens` an integer in 1..`max_tokens_cap`; `temperature` a finite number in 0..2;
`top_p` in (0, 1]; `seed` an integer in the int64 range; a message's content a string or a
list of `{"type": "text", "text": <string>}` parts. A client that sends nothing for
`read_timeout` seconds (headers or body) is dropped.

Requests are served one at a time (one model, CPU). Run it with
`python -m m3pdsl.evaluate.server --model DIR --port 8000`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import socket
import sys
import threading
import time
import uuid
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from m3pdsl.evaluate.generators import GeneratorError, LocalModel

DEFAULT_MAX_TOKENS = 2048
MAX_TOKENS_CAP = 8192  # the most `max_tokens` a request may ask for
MAX_PROMPT_TOKENS = 8192  # the longest prompt served (and never past the model's positions)
MAX_BODY_BYTES = 1 << 20  # the largest request body read
READ_TIMEOUT_S = 30.0  # a client silent this long while sending its request is dropped
MAX_TEMPERATURE = 2.0
SEED_RANGE = (-(2**63), 2**63 - 1)  # what torch's manual_seed takes, as OpenAI's int64
ROLES = ("system", "user", "assistant", "developer", "tool", "function")


class RequestError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def parse_body(raw: bytes) -> Any:
    """The request's JSON; RequestError 400 when it is not JSON (NaN and Infinity are not),
    or is nested deeper than the parser goes."""
    try:
        return json.loads(raw.decode("utf-8") if raw else "null", parse_constant=_no_constant)
    except RecursionError:
        raise RequestError(400, "the request body is nested too deeply") from None
    except UnicodeDecodeError:
        raise RequestError(400, "the request body is not UTF-8") from None
    except ValueError as err:
        raise RequestError(400, f"the request body is not JSON: {err}"[:300]) from None


def _content(msg: Any) -> dict[str, str]:
    if not isinstance(msg, dict) or "role" not in msg:
        raise RequestError(400, "each message needs a role and a content")
    role = msg["role"]
    if role not in ROLES:
        raise RequestError(400, f"a message's role must be one of {', '.join(ROLES)}")
    content = msg.get("content")
    if isinstance(content, list):  # [{"type": "text", "text": ...}, ...]
        parts = []
        for p in content:
            if not isinstance(p, dict) or p.get("type", "text") != "text":
                raise RequestError(400, 'a content part must be {"type": "text", "text": ...}')
            text = p.get("text", "")
            if not isinstance(text, str):
                raise RequestError(400, "a text part's text must be a string")
            parts.append(text)
        content = "".join(parts)
    if content is None:
        content = ""
    if not isinstance(content, str):
        raise RequestError(400, "a message's content must be text")
    return {"role": role, "content": content}


def _number(body: dict, key: str, default: float, lo: float, hi: float, lo_open=False) -> float:
    v = body.get(key)
    if v is None:
        return default
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise RequestError(400, f"{key} must be a number")
    v = float(v)
    low_ok = v > lo if lo_open else v >= lo
    if not (math.isfinite(v) and low_ok and v <= hi):
        span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise RequestError(400, f"{key} must be a finite number in {span}, got {v}")
    return v


def _integer(v: Any, key: str, lo: int, hi: int) -> int:
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int):
        raise RequestError(400, f"{key} must be an integer")
    if not lo <= v <= hi:
        raise RequestError(400, f"{key} must be in {lo}..{hi}, got {v}")
    return v


class ChatApp:
    """The model and the request logic, apart from the HTTP plumbing (so tests can call it)."""

    def __init__(
        self,
        model: LocalModel | str | os.PathLike,
        name: str | None = None,
        *,
        honour_grammar: bool = True,
        api_key: str | None = None,
        max_prompt_tokens: int = MAX_PROMPT_TOKENS,
        max_tokens_cap: int = MAX_TOKENS_CAP,
    ) -> None:
        if max_prompt_tokens < 1 or max_tokens_cap < 1:
            raise ValueError("max_prompt_tokens and max_tokens_cap must be positive")
        self.lm = model if isinstance(model, LocalModel) else LocalModel(model)
        self.name = name or Path(self.lm.path).name
        self.honour_grammar = honour_grammar
        self.api_key = api_key
        positions = getattr(getattr(self.lm.model, "config", None), "max_position_embeddings", None)
        if isinstance(positions, int) and positions > 1:
            max_prompt_tokens = min(max_prompt_tokens, positions - 1)
        self.max_prompt_tokens = max_prompt_tokens
        self.max_tokens_cap = max_tokens_cap
        self.lock = threading.Lock()
        self.created = int(time.time())

    def models(self) -> dict[str, Any]:
        return {
            "object": "list",
            "data": [
                {"id": self.name, "object": "model", "created": self.created, "owned_by": "m3pdsl"}
            ],
        }

    def _grammar(self, body: dict) -> str | None:
        so = body.get("structured_outputs")
        if not self.honour_grammar or so is None:
            return None
        if not isinstance(so, dict):
            raise RequestError(400, "structured_outputs must be an object")
        other = sorted(k for k, v in so.items() if k != "grammar" and v not in (None, False, ""))
        if other:
            raise RequestError(400, f"structured_outputs: only `grammar` is supported, not {other}")
        grammar = so.get("grammar")
        if grammar is None:
            return None
        if not isinstance(grammar, str) or not grammar.strip():
            raise RequestError(400, "structured_outputs.grammar must be a grammar text")
        return grammar

    def chat(self, body: Any) -> dict[str, Any]:
        if not isinstance(body, dict):
            raise RequestError(400, "the request body must be a JSON object")
        if body.get("stream"):
            raise RequestError(400, "stream is not supported by this server")
        model = body.get("model")
        if model not in (None, self.name):
            raise RequestError(404, f"The model `{model}` does not exist (serving `{self.name}`).")
        n = body.get("n")
        if n is not None and (isinstance(n, bool) or n != 1):
            raise RequestError(400, "only n=1 is supported")
        msgs = body.get("messages")
        if not isinstance(msgs, list) or not msgs:
            raise RequestError(400, "messages must be a non-empty list")
        messages = [_content(m) for m in msgs]
        key = "max_completion_tokens" if body.get("max_completion_tokens") is not None else None
        key = key or "max_tokens"
        max_tokens = body.get(key)
        max_tokens = (
            DEFAULT_MAX_TOKENS
            if max_tokens is None
            else _integer(max_tokens, key, 1, self.max_tokens_cap)
        )
        max_tokens = min(max_tokens, self.max_tokens_cap)
        temperature = _number(body, "temperature", 1.0, 0.0, MAX_TEMPERATURE)
        top_p = _number(body, "top_p", 1.0, 0.0, 1.0, lo_open=True)
        seed = body.get("seed")
        seed = None if seed is None else _integer(seed, "seed", *SEED_RANGE)
        grammar = self._grammar(body)
        with self.lock:
            prompt, table = self.lm.prompt_ids(messages)
            if len(prompt) > self.max_prompt_tokens:
                raise RequestError(
                    400,
                    f"the prompt is {len(prompt)} tokens, more than the {self.max_prompt_tokens} "
                    "this server takes (max_prompt_tokens)",
                )
            if grammar is not None and self.lm.placeholders:
                raise RequestError(
                    400, "this model writes number placeholders, which the grammar does not allow"
                )
            if grammar is not None:
                try:
                    matcher = self.lm.matcher(grammar)
                except ValueError as err:
                    raise RequestError(400, str(err)) from None
                ids, finish = self.lm.generate_one(
                    prompt, max_tokens, temperature, top_p, seed, matcher=matcher
                )
            else:
                ids, finish = self.lm.generate_batch(
                    [prompt], max_tokens, temperature, top_p, seed, tables=[table]
                )[0]
            text = self.lm.decode(ids, table)
        return {
            "id": f"chatcmpl-{uuid.uuid4().hex[:24]}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": self.name,
            "choices": [
                {
                    "index": 0,
                    "message": {"role": "assistant", "content": text},
                    "finish_reason": finish,
                    "logprobs": None,
                }
            ],
            "usage": {
                "prompt_tokens": len(prompt),
                "completion_tokens": len(ids),
                "total_tokens": len(prompt) + len(ids),
            },
        }


class _Handler(BaseHTTPRequestHandler):
    server_version = "m3pdsl-eval"
    app: ChatApp  # set on the subclass made per server
    quiet = True
    timeout = READ_TIMEOUT_S  # on the socket: a silent client does not hold its thread
    max_body = MAX_BODY_BYTES

    def log_message(self, format: str, *args: Any) -> None:
        if not self.quiet:
            super().log_message(format, *args)

    def _send(self, status: int, obj: dict, close: bool = False) -> None:
        data = json.dumps(obj).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        if close:
            self.send_header("Connection", "close")
            self.close_connection = True
        self.end_headers()
        self.wfile.write(data)

    def _error(self, status: int, message: str, close: bool = False) -> None:
        kind = "invalid_request_error" if status < 500 else "server_error"
        self._send(status, {"error": {"message": message, "type": kind, "code": status}}, close)

    def _body(self) -> bytes:
        """The request body, read only when its declared length is within the limit."""
        if self.headers.get("Transfer-Encoding"):
            raise RequestError(411, "send the body with a Content-Length, not Transfer-Encoding")
        length = self.headers.get("Content-Length")
        if length is None:
            raise RequestError(411, "a request body needs a Content-Length header")
        length = length.strip()
        if not length.isdigit() or len(length) > 20:
            raise RequestError(400, "Content-Length must be a non-negative integer")
        n = int(length)
        if n > self.max_body:
            raise RequestError(
                413,
                f"the request body is {n} bytes, more than the {self.max_body} this server reads",
            )
        # the whole body within `timeout` seconds, not one byte per `timeout` seconds
        deadline = time.monotonic() + self.timeout
        chunks, got = [], 0
        try:
            while got < n:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError
                self.connection.settimeout(left)
                chunk = self.rfile.read1(min(1 << 16, n - got))
                if not chunk:
                    raise RequestError(400, f"the request body ended after {got} of {n} bytes")
                chunks.append(chunk)
                got += len(chunk)
        finally:
            self.connection.settimeout(self.timeout)
        return b"".join(chunks)

    def _linger(self) -> None:
        """Before closing on a body left unread: end our side, and take (and drop) a little of
        what the client still sends, so that it reads the answer rather than a reset."""
        with contextlib.suppress(OSError):
            self.wfile.flush()
            self.connection.shutdown(socket.SHUT_WR)
            self.connection.settimeout(0.5)
            for _ in range(16):
                if not self.connection.recv(1 << 16):
                    break

    def _authorised(self) -> bool:
        key = self.app.api_key
        if not key or self.headers.get("Authorization") == f"Bearer {key}":
            return True
        self._error(401, "missing or wrong API key")
        return False

    def do_GET(self) -> None:
        path = self.path.split("?")[0].rstrip("/")
        if path in ("/health", ""):
            self._send(200, {"status": "ok"})
        elif not self._authorised():
            return
        elif path == "/v1/models":
            self._send(200, self.app.models())
        else:
            self._error(404, f"no route {self.path}")

    def do_POST(self) -> None:
        if not self._authorised():
            return
        if self.path.split("?")[0].rstrip("/") != "/v1/chat/completions":
            self._error(404, f"no route {self.path}")
            return
        try:
            raw = self._body()
        except RequestError as err:  # the body is not read: the connection cannot go on
            with contextlib.suppress(OSError):
                self._error(err.status, err.message, close=True)
            self._linger()
            return
        except (TimeoutError, OSError):  # the client went silent or away while sending
            self.close_connection = True
            with contextlib.suppress(OSError):
                self._error(408, f"the request body did not come within {self.timeout:g} s", True)
            return
        try:
            self._send(200, self.app.chat(parse_body(raw)))
        except RequestError as err:
            self._error(err.status, err.message)
        except Exception as err:  # a failed generation is the request's 500, never the server's end
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"{type(err).__name__}: {err}"[:2000])


class ChatServer:
    """`ChatApp` behind a threading HTTP server; `port=0` picks a free port (see `url`)."""

    def __init__(
        self,
        app: ChatApp,
        host: str = "127.0.0.1",
        port: int = 0,
        quiet: bool = True,
        *,
        read_timeout: float = READ_TIMEOUT_S,
        max_body: int = MAX_BODY_BYTES,
    ):
        if not read_timeout > 0 or max_body < 1:
            raise ValueError("read_timeout and max_body must be positive")
        attrs = {"app": app, "quiet": quiet, "timeout": read_timeout, "max_body": max_body}
        handler = type("Handler", (_Handler,), attrs)
        self.app = app
        self.httpd = ThreadingHTTPServer((host, port), handler)
        self.httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}"

    def start(self) -> ChatServer:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        self.httpd.serve_forever()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(5)

    def __enter__(self) -> ChatServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m m3pdsl.evaluate.server",
        description="Serve a local model (HF folder or PEFT adapter) as an OpenAI-compatible "
        "chat endpoint that honours vLLM's structured_outputs grammar field.",
        epilog="exit status: 0 stopped by Ctrl-C, 2 bad usage or a model that cannot be loaded",
    )
    p.add_argument("--model", required=True, metavar="DIR", help="model or adapter folder")
    p.add_argument("--host", default="127.0.0.1", help="address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (0: any free one)")
    p.add_argument("--name", help="served model name (default: the folder's name)")
    p.add_argument("--api-key-env", metavar="VAR", help="require the key in this variable")
    p.add_argument(
        "--ignore-grammar", action="store_true", help="ignore structured_outputs (for testing)"
    )
    p.add_argument(
        "--max-prompt-tokens",
        type=int,
        default=MAX_PROMPT_TOKENS,
        metavar="N",
        help=f"refuse longer prompts (default {MAX_PROMPT_TOKENS}, at most the model's positions)",
    )
    p.add_argument(
        "--max-tokens-cap",
        type=int,
        default=MAX_TOKENS_CAP,
        metavar="N",
        help=f"the most max_tokens a request may ask for (default {MAX_TOKENS_CAP})",
    )
    p.add_argument("--verbose", action="store_true", help="log every request")
    args = p.parse_args(argv)
    if args.max_prompt_tokens < 1 or args.max_tokens_cap < 1:
        p.error("--max-prompt-tokens and --max-tokens-cap must be positive")
    key = None
    if args.api_key_env:
        key = os.environ.get(args.api_key_env)
        if not key:
            print(f"m3p serve: ${args.api_key_env} is not set", file=sys.stderr)
            return 2
    try:
        app = ChatApp(
            args.model,
            args.name,
            honour_grammar=not args.ignore_grammar,
            api_key=key,
            max_prompt_tokens=args.max_prompt_tokens,
            max_tokens_cap=args.max_tokens_cap,
        )
        server = ChatServer(app, args.host, args.port, quiet=not args.verbose)
    except GeneratorError as err:
        print(f"m3p serve: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(
            f"m3p serve: cannot listen on {args.host}:{args.port}: {err.strerror}", file=sys.stderr
        )
        return 2
    print(f"serving {app.name} on {server.url}/v1", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.httpd.server_close()
    return 0


__all__ = ["ChatApp", "ChatServer", "main"]


if __name__ == "__main__":
    sys.exit(main())
