"""The files the tool is given and the files it writes.

Reading: only regular files (a FIFO, a device such as `/dev/zero`, a folder or a socket is
refused before it is read, never blocking: a FIFO is opened with O_NONBLOCK), and at most a
size cap; a JSONL file is streamed line by line, each line capped. Writing: atomically, a
temporary file beside the target, flushed, fsynced and renamed over it (`os.replace`), so a
reader, or a later run after a kill at any moment, finds the old content or the new one, never
a torn file. Output paths are checked before any work (`check_output`, `check_output_dir`).

Every refusal is a `FileError` (a ValueError) whose message is one line naming the path.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import secrets
import stat
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

MIB = 1 << 20
TEXT_LIMIT = 16 * MIB  # a mission, an IR JSON file, a program
DOCUMENT_LIMIT = 128 * MIB  # one JSON document: an evaluation's results.json
LINE_LIMIT = 16 * MIB  # one line of a JSONL file (a bench split, the generator's progress)


class FileError(ValueError):
    """A file that cannot be read or written as asked; the message is one line."""


def _mib(n: float) -> str:
    return f"{n / MIB:.1f} MiB" if n < 10 * MIB else f"{n / MIB:.0f} MiB"


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a plain file"


def _not_regular(path: str, mode: int) -> FileError:
    return FileError(f"{path}: not a regular file ({_kind(mode)})")


def open_regular(path: str | os.PathLike) -> IO[bytes]:
    """`path` opened for reading in binary, only if it is a regular file (symlinks followed).

    The type is checked with stat before the open (opening a device can act on it) and again
    on the open descriptor (the path may have changed in between); the open never blocks."""
    name = os.fspath(path)
    try:
        st = os.stat(name)
    except OSError as err:
        raise FileError(f"cannot read {name}: {err.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise _not_regular(name, st.st_mode)
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except OSError as err:
        if err.errno in (errno.ENXIO, errno.ENODEV):
            raise FileError(f"{name}: not a regular file") from None
        raise FileError(f"cannot read {name}: {err.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _not_regular(name, st.st_mode)
        flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        fcntl.fcntl(fd, fcntl.F_SETFL, flags & ~os.O_NONBLOCK)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _over(name: str, size: float | None, limit: int, what: str) -> FileError:
    """`size` None: more than the limit, by how much not known (a stream)."""
    how = "" if size is None else f" {_mib(size)},"
    return FileError(f"{name}: the {what} is{how} over the {_mib(limit)} limit")


def read_bytes(path: str | os.PathLike, limit: int = TEXT_LIMIT, what: str = "file") -> bytes:
    """At most `limit` bytes of a regular file (`-`: standard input), else FileError."""
    name = os.fspath(path)
    if name == "-":
        if sys.stdin is None:
            raise FileError("cannot read <stdin>: there is no standard input")
        stream = getattr(sys.stdin, "buffer", None)  # None: a text stream put in its place
        try:
            data = sys.stdin.read(limit + 1).encode() if stream is None else stream.read(limit + 1)
        except OSError as err:
            raise FileError(f"cannot read <stdin>: {err.strerror}") from None
        if len(data) > limit:
            raise _over("<stdin>", None, limit, what)
        return data
    with open_regular(name) as f:
        size = os.fstat(f.fileno()).st_size
        if size > limit:
            raise _over(name, size, limit, what)
        try:
            data = f.read(limit + 1)  # it may have grown since the fstat
        except OSError as err:
            raise FileError(f"cannot read {name}: {err.strerror}") from None
    if len(data) > limit:
        raise _over(name, None, limit, what)
    return data


def _decode(data: bytes, name: str) -> str:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise FileError(f"cannot read {name}: it is not UTF-8 text") from None
    # the newline translation of a file opened in text mode, as `Path.read_text` gives
    return text.replace("\r\n", "\n").replace("\r", "\n") if "\r" in text else text


def read_text(path: str | os.PathLike, limit: int = TEXT_LIMIT, what: str = "file") -> str:
    """A regular file (`-`: standard input) of at most `limit` bytes as UTF-8 text."""
    name = os.fspath(path)
    return _decode(read_bytes(name, limit, what), "<stdin>" if name == "-" else name)


def iter_lines(path: str | os.PathLike, line_limit: int = LINE_LIMIT) -> Iterator[tuple[int, str]]:
    """(line number from 1, text without its newline) of each line of a regular file, read one
    line at a time, each at most `line_limit` bytes; blank lines are skipped."""
    name = os.fspath(path)
    with open_regular(name) as f:
        for n, raw in enumerate(iter(lambda: f.readline(line_limit + 1), b""), 1):
            if len(raw) > line_limit and not raw.endswith(b"\n"):
                raise FileError(f"{name}: line {n} is over the {_mib(line_limit)} limit")
            try:
                text = raw.decode("utf-8").rstrip("\r\n")
            except UnicodeDecodeError:
                raise FileError(f"{name}: line {n} is not UTF-8 text") from None
            if text.strip():
                yield n, text


def load_json(text: str, name: str) -> Any:
    """A JSON document, or FileError with the place it stops being JSON (nesting too deep
    included)."""
    import json

    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise FileError(f"{name}: not JSON ({err.msg}, line {err.lineno})") from None
    except RecursionError:
        raise FileError(f"{name}: not JSON this tool reads (nested too deeply)") from None
    except ValueError as err:  # e.g. an integer of more digits than Python converts
        raise FileError(f"{name}: not JSON this tool reads ({str(err)[:80]})") from None


# writing --------------------------------------------------------------------------------------


def _target(path: str | os.PathLike) -> str:
    """The file a write to `path` changes: through symlinks, so a link keeps pointing at it."""
    name = os.fspath(path)
    return os.path.realpath(name) if os.path.islink(name) else name


def _stream(st: os.stat_result | None) -> bool:
    """A target written straight through, not replaced: a character device (`/dev/null`) or a
    FIFO (a shell's `>(...)`)."""
    return st is not None and (stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode))


def _stat(name: str) -> os.stat_result | None:
    try:
        return os.stat(name)
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as err:
        raise FileError(f"cannot write {name}: {err.strerror}") from None


def check_output(
    path: str | os.PathLike,
    suffixes: tuple[str, ...] | None = None,
    stdout: bool = False,
    what: str = "output",
) -> None:
    """Refuse, before any work, an output path the write would fail on: `-` where standard
    output is not meant (`stdout`), a folder, a socket or block device, a missing or
    unwritable folder, a suffix not in `suffixes` (lower-case, with the dot)."""
    name = os.fspath(path)
    if name == "-":
        if stdout:
            return
        raise FileError(f"-: the {what} needs a file name here (`-` is not standard output)")
    if not name:
        raise FileError(f"the {what} needs a file name")
    target = _target(name)
    st = _stat(target)
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise FileError(f"{name}: is a folder, give a file name for the {what}")
    if st is not None and not stat.S_ISREG(st.st_mode) and not _stream(st):
        raise _not_regular(name, st.st_mode)
    if suffixes is not None and not _stream(st):
        suffix = Path(target).suffix.lower()
        if suffix not in suffixes:
            have = f"`{suffix}`" if suffix else "no extension"
            raise FileError(
                f"{name}: {have}; the {what} is written as {', '.join(suffixes)} (name it so)"
            )
    if _stream(st):
        if not os.access(target, os.W_OK):
            raise FileError(f"{name}: not writable")
        return
    parent = os.path.dirname(os.path.abspath(target)) or "."
    pst = _stat(parent)
    if pst is None:
        raise FileError(f"{name}: no folder {parent}")
    if not stat.S_ISDIR(pst.st_mode):
        raise FileError(f"{name}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FileError(f"{name}: the folder {parent} is not writable")


def check_output_dir(path: str | os.PathLike, what: str = "output folder") -> None:
    """Refuse, before any work, an output folder that cannot be made or written: a path that is
    not a folder, or whose nearest existing ancestor is not a writable folder."""
    name = os.fspath(path)
    if not name:
        raise FileError(f"the {what} needs a name")
    probe = os.path.abspath(name)
    while True:
        st = _stat(probe)
        if st is not None:
            break
        up = os.path.dirname(probe)
        if up == probe:
            raise FileError(f"{name}: no folder to make it in")
        probe = up
    if not stat.S_ISDIR(st.st_mode):
        if probe == os.path.abspath(name):
            raise FileError(f"{name}: not a folder")
        raise FileError(f"{name}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise FileError(f"{name}: the folder {probe} is not writable")


def _fsync_dir(folder: str) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[str]:
    """A temporary path beside `path` (same folder, same suffix, so a writer that picks its
    format by the extension picks the same) to write; when the block ends without an error it
    is fsynced and renamed over `path`, else removed. The new file keeps the mode of the one it
    replaces (else 0666 less the umask). A FIFO or character device target is written straight
    through: the path itself is yielded."""
    name = os.fspath(path)
    target = _target(name)
    st = _stat(target)
    if _stream(st):
        yield target
        return
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise _not_regular(name, st.st_mode)
    folder = os.path.dirname(os.path.abspath(target))
    base = os.path.basename(target)
    suffix = Path(base).suffix
    for _ in range(100):
        tmp = os.path.join(folder, f".{base}.{secrets.token_hex(4)}.tmp{suffix}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
            break
        except FileExistsError:
            continue
        except OSError as err:
            raise FileError(f"cannot write {name}: {err.strerror}") from None
    else:
        raise FileError(f"cannot write {name}: no free temporary name in {folder}")
    try:
        if st is not None:
            os.fchmod(fd, stat.S_IMODE(st.st_mode))
            with contextlib.suppress(OSError):
                os.fchown(fd, st.st_uid, st.st_gid)
        os.close(fd)
        fd = -1
        yield tmp
        fd = os.open(tmp, os.O_RDONLY | os.O_CLOEXEC)
        os.fsync(fd)
        os.close(fd)
        fd = -1
        os.replace(tmp, target)
        _fsync_dir(folder)
    except BaseException:
        if fd >= 0:
            os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w") -> Iterator[IO[Any]]:
    """`open(path, mode)` ("w" or "wb") on a temporary file that replaces `path` when the block
    ends without an error (see `atomic_path`)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes a new file: mode 'w' or 'wb', not {mode!r}")
    name = os.fspath(path)
    text = {} if "b" in mode else {"encoding": "utf-8"}
    try:
        with atomic_path(name) as tmp:
            if tmp == _target(name):  # a stream: straight through, without blocking on a FIFO
                fd = _open_stream(name, tmp)
            else:
                fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC | os.O_CLOEXEC)
            with os.fdopen(fd, mode, **text) as f:
                yield f
                f.flush()
    except FileError:
        raise
    except OSError as err:
        raise FileError(f"cannot write {name}: {err.strerror}") from None


def _open_stream(name: str, target: str) -> int:
    try:
        fd = os.open(target, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except OSError as err:
        if err.errno == errno.ENXIO:
            raise FileError(f"{name}: a FIFO no process reads") from None
        raise FileError(f"cannot write {name}: {err.strerror}") from None
    flags = fcntl.fcntl(fd, fcntl.F_GETFL)
    fcntl.fcntl(fd, fcntl.F_SETFL, flags & ~os.O_NONBLOCK)
    return fd


def write_atomic(path: str | os.PathLike, data: str | bytes) -> None:
    """Write `data` to `path` atomically (see `atomic_path`); `-` writes to standard output."""
    if os.fspath(path) == "-":
        if isinstance(data, bytes):
            sys.stdout.flush()
            sys.stdout.buffer.write(data)
        else:
            sys.stdout.write(data)
        sys.stdout.flush()
        return
    with atomic_open(path, "wb" if isinstance(data, bytes) else "w") as f:
        f.write(data)


def write_with(path: str | os.PathLike, writer) -> None:
    """`writer(p)` writes the file at the path it is given (a plot's savefig, HiGHS's
    writeModel); it gets a temporary path beside `path` that then replaces it atomically."""
    name = os.fspath(path)
    try:
        with atomic_path(name) as tmp:
            writer(tmp)
    except FileError:
        raise
    except OSError as err:
        raise FileError(f"cannot write {name}: {err.strerror}") from None


__all__ = [
    "DOCUMENT_LIMIT",
    "LINE_LIMIT",
    "MIB",
    "TEXT_LIMIT",
    "FileError",
    "atomic_open",
    "atomic_path",
    "check_output",
    "check_output_dir",
    "iter_lines",
    "load_json",
    "open_regular",
    "read_bytes",
    "read_text",
    "write_atomic",
    "write_with",
]
