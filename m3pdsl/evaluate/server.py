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

Requests are served one at a time (one model, CPU). Run it with
`python -m m3pdsl.evaluate.server --model DIR --port 8000`.
"""

from __future__ import annotations

import argparse
import json
import os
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


class RequestError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def _content(msg: Any) -> dict[str, str]:
    if not isinstance(msg, dict) or "role" not in msg:
        raise RequestError(400, "each message needs a role and a content")
    content = msg.get("content")
    if isinstance(content, list):  # [{"type": "text", "text": ...}, ...]
        content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
    if content is None:
        content = ""
    if not isinstance(content, str):
        raise RequestError(400, "a message's content must be text")
    return {"role": str(msg["role"]), "content": content}


class ChatApp:
    """The model and the request logic, apart from the HTTP plumbing (so tests can call it)."""

    def __init__(
        self,
        model: LocalModel | str | os.PathLike,
        name: str | None = None,
        *,
        honour_grammar: bool = True,
        api_key: str | None = None,
    ) -> None:
        self.lm = model if isinstance(model, LocalModel) else LocalModel(model)
        self.name = name or Path(self.lm.path).name
        self.honour_grammar = honour_grammar
        self.api_key = api_key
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
        if (body.get("n") or 1) != 1:
            raise RequestError(400, "only n=1 is supported")
        msgs = body.get("messages")
        if not isinstance(msgs, list) or not msgs:
            raise RequestError(400, "messages must be a non-empty list")
        messages = [_content(m) for m in msgs]
        max_tokens = body.get("max_completion_tokens") or body.get("max_tokens")
        max_tokens = DEFAULT_MAX_TOKENS if max_tokens is None else max_tokens
        temperature = body.get("temperature")
        temperature = 1.0 if temperature is None else temperature
        top_p = body.get("top_p")
        top_p = 1.0 if top_p is None else top_p
        seed = body.get("seed")
        try:
            max_tokens, temperature, top_p = int(max_tokens), float(temperature), float(top_p)
            seed = None if seed is None else int(seed)
        except (TypeError, ValueError):
            raise RequestError(
                400, "max_tokens, temperature, top_p, seed must be numbers"
            ) from None
        if max_tokens < 1 or temperature < 0 or not 0 < top_p <= 1:
            raise RequestError(400, "need max_tokens >= 1, temperature >= 0, 0 < top_p <= 1")
        grammar = self._grammar(body)
        with self.lock:
            prompt, table = self.lm.prompt_ids(messages)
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

    def log_message(self, format: str, *args: Any) -> None:
        if not self.quiet:
            super().log_message(format, *args)

    def _send(self, status: int, obj: dict) -> None:
        data = json.dumps(obj).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def _error(self, status: int, message: str) -> None:
        kind = "invalid_request_error" if status < 500 else "server_error"
        self._send(status, {"error": {"message": message, "type": kind, "code": status}})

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
            n = int(self.headers.get("Content-Length") or 0)
            body = json.loads(self.rfile.read(n) or b"null")
        except ValueError:
            self._error(400, "the request body is not JSON")
            return
        try:
            self._send(200, self.app.chat(body))
        except RequestError as err:
            self._error(err.status, err.message)
        except Exception as err:  # a failed generation is the request's 500, never the server's end
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"{type(err).__name__}: {err}"[:2000])


class ChatServer:
    """`ChatApp` behind a threading HTTP server; `port=0` picks a free port (see `url`)."""

    def __init__(self, app: ChatApp, host: str = "127.0.0.1", port: int = 0, quiet: bool = True):
        handler = type("Handler", (_Handler,), {"app": app, "quiet": quiet})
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
    p.add_argument("--verbose", action="store_true", help="log every request")
    args = p.parse_args(argv)
    key = None
    if args.api_key_env:
        key = os.environ.get(args.api_key_env)
        if not key:
            print(f"m3p serve: ${args.api_key_env} is not set", file=sys.stderr)
            return 2
    try:
        app = ChatApp(args.model, args.name, honour_grammar=not args.ignore_grammar, api_key=key)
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
