"""The loopback chat server under bad requests (issue 31, item 8).

Each case goes over a real socket to a real `ChatServer` on 127.0.0.1 serving a tiny random
model: requests without a usable Content-Length, bodies over the cap, a 100k-deep JSON body,
NaN and Infinity, values out of range, content parts that are not text, a prompt over the
token cap (a 1 MB one included), and clients that go silent. Every one is answered with a 4xx
and a JSON error that names the reason, quickly, and the server then still answers a good
request.
"""

from __future__ import annotations

import json
import socket
import time

import pytest

pytest.importorskip("transformers")

READ_TIMEOUT = 2.0
PROMPT_CAP = 256
GOOD = {"messages": [{"role": "user", "content": "plan a grasp"}], "max_tokens": 4, "seed": 1}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from m3pdsl.bench.generate import build_plan, make_sample
    from m3pdsl.evaluate.generators import LocalModel
    from m3pdsl.evaluate.server import ChatApp, ChatServer
    from m3pdsl.lm.tiny import build_tiny

    plan = build_plan()
    samples = [make_sample(t, 0)[0] for t in [p for p in plan if p.family == "footstep"][:2]]
    tiny = build_tiny(tmp_path_factory.mktemp("tiny"), samples, vocab_size=512)
    app = ChatApp(LocalModel(tiny), "tiny", max_prompt_tokens=PROMPT_CAP)
    with ChatServer(app, read_timeout=READ_TIMEOUT) as srv:
        yield srv


def _address(server) -> tuple[str, int]:
    host, port = server.httpd.server_address[:2]
    return host, port


def _read_response(sock: socket.socket) -> tuple[int, dict]:
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError(f"the server closed the connection without a response: {data!r}")
        data += chunk
    head, body = data.split(b"\r\n\r\n", 1)
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers = dict(line.split(": ", 1) for line in lines[1:] if ": " in line)
    n = int(headers["Content-Length"])
    while len(body) < n:
        chunk = sock.recv(65536)
        if not chunk:
            break
        body += chunk
    return status, json.loads(body[:n])


def _raw(server, head: str, body: bytes = b"", timeout: float = 20.0) -> tuple[int, dict]:
    """Send `head` (the request line and headers, without the blank line) and `body` over a
    fresh socket, keeping its sending side open (a server that waits for more would hang)."""
    with socket.create_connection(_address(server), timeout=timeout) as sock:
        sock.sendall(head.encode("latin-1") + b"\r\n\r\n" + body)
        return _read_response(sock)


def _post(server, body: bytes | str | dict | list, extra: str = "") -> tuple[int, dict]:
    if isinstance(body, dict | list):
        body = json.dumps(body)
    if isinstance(body, str):
        body = body.encode()
    head = (
        "POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
        f"Content-Length: {len(body)}{extra}"
    )
    return _raw(server, head, body)


def _assert_good(server) -> None:
    status, obj = _post(server, GOOD)
    assert status == 200, obj
    assert isinstance(obj["choices"][0]["message"]["content"], str)


def _assert_refused(status: int, obj: dict, code: int, *words: str) -> None:
    assert status == code, (status, obj)
    err = obj["error"]
    assert err["code"] == code and err["type"] == "invalid_request_error"
    for w in words:
        assert w in err["message"], (w, err["message"])


def test_a_good_request_works(server):
    _assert_good(server)


@pytest.mark.parametrize(
    "length, code, words",
    [
        (None, 411, ["Content-Length"]),
        ("-1", 400, ["non-negative integer"]),
        ("abc", 400, ["non-negative integer"]),
        ("1e3", 400, ["non-negative integer"]),
        (str(50 << 20), 413, ["52428800 bytes", "1048576"]),  # declared, never read
    ],
    ids=["missing", "negative", "not-a-number", "float", "50MB"],
)
def test_content_length_is_required_and_capped(server, length, code, words):
    head = "POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json"
    if length is not None:
        head += f"\r\nContent-Length: {length}"
    t0 = time.monotonic()
    status, obj = _raw(server, head, b'{"messages": [')  # more would follow; it is not read
    assert time.monotonic() - t0 < READ_TIMEOUT  # answered at once, not after waiting
    _assert_refused(status, obj, code, *words)
    _assert_good(server)


def _chat(**fields) -> dict:
    return {"messages": [{"role": "user", "content": "hi"}], "max_tokens": 4, **fields}


@pytest.mark.parametrize(
    "body, words",
    [
        ("[" * 100_000 + "]" * 100_000, ["nested too deeply"]),
        ('{"messages": [{"role": "user", "content": "hi"}], "temperature": NaN}', ["NaN"]),
        ('{"messages": [{"role": "user", "content": "hi"}], "max_tokens": Infinity}', ["Infinity"]),
        ("{not json", ["not JSON"]),
        (b"\xff\xfe{}", ["UTF-8"]),
        (_chat(max_tokens=0), ["max_tokens", "1..8192"]),
        (_chat(max_tokens=-5), ["max_tokens"]),
        (_chat(max_tokens=10**9), ["max_tokens", "8192"]),
        (_chat(max_tokens=2.5), ["max_tokens must be an integer"]),
        (_chat(max_tokens="16"), ["max_tokens must be an integer"]),
        (_chat(max_tokens=True), ["max_tokens must be an integer"]),
        (_chat(max_completion_tokens=10**30), ["max_completion_tokens"]),
        (_chat(temperature=-1), ["temperature"]),
        (_chat(temperature=1e308), ["temperature"]),
        (_chat(temperature="hot"), ["temperature must be a number"]),
        (_chat(top_p=0), ["top_p", "(0, 1]"]),
        (_chat(top_p=1.5), ["top_p"]),
        (_chat(seed=10**30), ["seed", "9223372036854775807"]),
        (_chat(seed="7"), ["seed must be an integer"]),
        (_chat(seed=1.5), ["seed must be an integer"]),
        (_chat(n=2), ["n=1"]),
        ({"messages": [{"role": "user", "content": [{"type": "text", "text": 5}]}]}, ["string"]),
        ({"messages": [{"role": "user", "content": [{"type": "image_url"}]}]}, ["text"]),
        ({"messages": [{"role": "user", "content": [7]}]}, ["text"]),
        ({"messages": [{"role": "user", "content": {"text": "hi"}}]}, ["content must be text"]),
        ({"messages": [{"role": ["user"], "content": "hi"}]}, ["role"]),
        ({"messages": []}, ["non-empty"]),
        ([1, 2, 3], ["JSON object"]),
    ],
    ids=[
        "100k-deep",
        "NaN",
        "Infinity",
        "not-json",
        "not-utf8",
        "max_tokens-0",
        "max_tokens-negative",
        "max_tokens-1e9",
        "max_tokens-float",
        "max_tokens-string",
        "max_tokens-bool",
        "max_completion_tokens-1e30",
        "temperature-negative",
        "temperature-1e308",
        "temperature-string",
        "top_p-0",
        "top_p-1.5",
        "seed-1e30",
        "seed-string",
        "seed-float",
        "n-2",
        "text-part-not-string",
        "image-part",
        "part-not-object",
        "content-object",
        "role-list",
        "no-messages",
        "body-list",
    ],
)
def test_bad_values_are_400_and_the_server_stays_up(server, body, words):
    status, obj = _post(server, body)
    _assert_refused(status, obj, 400, *words)
    _assert_good(server)


def test_a_prompt_over_the_cap_is_refused_before_any_generation(server):
    long = {"messages": [{"role": "user", "content": "walker goal 0.5 " * 400}], "max_tokens": 8}
    status, obj = _post(server, long)
    _assert_refused(status, obj, 400, "tokens", f"the {PROMPT_CAP} this server takes")
    # a 1 MB prompt (within the body cap): refused in seconds, the model never runs on it
    huge = {"messages": [{"role": "user", "content": "box 1.5 " * 125_000}], "max_tokens": 2048}
    t0 = time.monotonic()
    status, obj = _post(server, huge)
    assert time.monotonic() - t0 < 30
    _assert_refused(status, obj, 400, f"the {PROMPT_CAP} this server takes")
    _assert_good(server)


def test_a_silent_client_is_dropped_and_the_server_stays_up(server):
    # the headers never finish
    with socket.create_connection(_address(server), timeout=20) as sock:
        sock.sendall(b"POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\n")
        t0 = time.monotonic()
        assert sock.recv(65536) == b""  # closed by the server's read timeout
        assert time.monotonic() - t0 < READ_TIMEOUT + 5
    # the body stops half way
    with socket.create_connection(_address(server), timeout=20) as sock:
        sock.sendall(b"POST /v1/chat/completions HTTP/1.1\r\nContent-Length: 100\r\n\r\n{")
        t0 = time.monotonic()
        status, obj = _read_response(sock)
        assert status == 408 and "did not come" in obj["error"]["message"]
        assert time.monotonic() - t0 < READ_TIMEOUT + 5
    # the body drips in, a byte well within each read timeout: the whole body has a deadline
    with socket.create_connection(_address(server), timeout=20) as sock:
        sock.sendall(b"POST /v1/chat/completions HTTP/1.1\r\nContent-Length: 1000\r\n\r\n")
        t0 = time.monotonic()
        sock.settimeout(READ_TIMEOUT / 4)
        status = None
        for _ in range(40):
            try:
                status, obj = _read_response(sock)
                break
            except TimeoutError:
                pass
            try:
                sock.sendall(b" ")
            except OSError:  # closed: the answer is in already
                status, obj = _read_response(sock)
                break
        assert status == 408, "the dripping client was not dropped"
        assert time.monotonic() - t0 < READ_TIMEOUT + 5
    _assert_good(server)


def test_the_app_refuses_the_same_values_without_http(server):
    """`ChatApp.chat` is the one place the values are checked (tests call it directly)."""
    from m3pdsl.evaluate.server import RequestError

    with pytest.raises(RequestError, match="temperature"):
        server.app.chat(_chat(temperature=float("nan")))
    with pytest.raises(RequestError, match="max_tokens"):
        server.app.chat(_chat(max_tokens=float("inf")))
