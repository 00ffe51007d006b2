"""How the sandbox is confined: what of the host it sees, who it runs as, what it may call.

- :func:`exposure`: the host paths a sandboxed Python needs, read-only: the interpreter (its
  executable and the symlinks to it, its standard library, libpython), the virtual environment,
  this package, the system's shared libraries, ``/etc/ld.so.cache`` and
  ``/sys/devices/system/cpu``. Bubblewrap binds exactly these (:func:`bwrap_command`); Landlock
  allows reading exactly these (:func:`landlock_ruleset`, the ``rlimits`` mode).
- :func:`sandbox_ids`: a user and group of the sandbox's own (a fresh, unused id per run) when
  the parent is root, so that RLIMIT_NPROC holds (the kernel exempts root from it), the program
  cannot signal, trace or read the memory of anything outside, and owns nothing on the host.
- :func:`seccomp_filter`: a seccomp filter (x86_64) refusing the system calls a program in the
  paper's format never needs and an attacker wants: new namespaces (a user namespace would give
  it a private, unbounded tmpfs), mounts, ptrace and process_vm_*, kernel keyrings, BPF,
  perf_event_open, userfaultfd, io_uring, memfd_create and SysV shared memory (memory that no
  RLIMIT_AS counts), module loading, kexec, and every x32 and 32-bit system call.
"""

from __future__ import annotations

import ctypes
import glob
import os
import platform
import secrets
import shutil
import stat
import subprocess
import sys
import sysconfig
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

# --------------------------------------------------------------------------------------------
# what the sandbox sees


@dataclass(frozen=True)
class Exposure:
    """Host paths shown to the sandbox read-only, at their own (real) paths, and the symlinks
    (target, path) that lead to them."""

    read_only: tuple[str, ...]
    symlinks: tuple[tuple[str, str], ...]
    package_root: str  # the folder that holds the package (PYTHONPATH)

    def covers(self, path: str) -> bool:
        return any(path == p or path.startswith(p.rstrip("/") + "/") for p in self.read_only)


def _resolve(path: str, links: list[tuple[str, str]], depth: int = 0) -> str:
    """The real path of `path`, recording every symlink met on the way as (target, link)."""
    if depth > 40:
        raise OSError(f"too many levels of symbolic links in {path}")
    parts = Path(os.path.abspath(path)).parts
    cur = "/"
    for part in parts[1:]:
        nxt = os.path.join(cur, part)
        if os.path.islink(nxt):
            target = os.readlink(nxt)
            links.append((target, nxt))
            nxt = _resolve(os.path.join(os.path.dirname(nxt), target), links, depth + 1)
        cur = os.path.normpath(nxt)
    return cur


def _library_dirs() -> list[str]:
    multiarch = sysconfig.get_config_var("MULTIARCH") or ""
    dirs = [f"/lib/{multiarch}", f"/usr/lib/{multiarch}"] if multiarch else []
    dirs = [d for d in dirs if os.path.isdir(d)]
    if not dirs:  # a distribution without multiarch folders keeps its libraries in /usr/lib
        dirs = [d for d in ("/lib", "/usr/lib") if os.path.isdir(d)]
    dirs += [d for d in ("/lib64", "/usr/lib64", "/lib32", "/usr/lib32") if os.path.isdir(d)]
    return dirs


def _mapped_libraries() -> list[str]:
    """Shared objects this process has mapped (libpython where it lives apart, say)."""
    out = []
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                path = line.split(None, 5)[-1].strip() if line.count(" ") >= 5 else ""
                if path.startswith(("/usr/", "/lib", "/opt/")) and ".so" in path:
                    out.append(path)
    except OSError:
        pass
    return out


@cache
def exposure() -> Exposure:
    """What a sandboxed interpreter needs of the host (computed once per process)."""
    import m3pdsl

    links: list[tuple[str, str]] = []
    ro: list[str] = []

    def need(path: str) -> None:
        if os.path.lexists(path):
            ro.append(_resolve(path, links))

    need(sys.executable)
    base = os.path.realpath(sys.base_prefix)
    prefix = os.path.realpath(sys.prefix)
    for entry in sys.path:
        if entry and os.path.isabs(entry) and os.path.exists(entry):
            real = os.path.realpath(entry)
            if real.startswith((base + "/", prefix + "/")):
                need(entry)
    libdir = sysconfig.get_config_var("LIBDIR")
    if libdir and sysconfig.get_config_var("Py_ENABLE_SHARED"):
        for lib in glob.glob(os.path.join(libdir, "libpython*.so*")):
            need(lib)
    if prefix != base:
        need(sys.prefix)
    package = str(Path(m3pdsl.__file__).resolve().parent)
    need(package)
    for d in _library_dirs():
        need(d)
    for lib in _mapped_libraries():
        if os.path.exists(lib):
            need(os.path.dirname(lib))
    for f in ("/etc/ld.so.cache", "/sys/devices/system/cpu"):
        need(f)
    ro = sorted(set(ro))
    # keep the outermost of nested paths
    kept: list[str] = []
    for p in ro:
        if not any(p == k or p.startswith(k.rstrip("/") + "/") for k in kept):
            kept.append(p)
    exp = Exposure(tuple(kept), (), str(Path(package).parent))
    sym = sorted({(t, p) for t, p in links if not exp.covers(p)}, key=lambda x: x[1])
    return Exposure(tuple(kept), tuple(sym), exp.package_root)


# --------------------------------------------------------------------------------------------
# who it runs as

_ID_BASE = 1_800_000_000
_ID_SPAN = 100_000_000


def _world_readable(path: str, ancestors: bool) -> bool:
    try:
        st = os.stat(path)
    except OSError:
        return False
    need = 0o005 if stat.S_ISDIR(st.st_mode) else 0o004
    if st.st_mode & need != need:
        return False
    if ancestors:
        parent = os.path.dirname(path)
        while parent and parent != "/":
            try:
                if os.stat(parent).st_mode & 0o001 == 0:
                    return False
            except OSError:
                return False
            parent = os.path.dirname(parent)
    return True


def sandbox_ids(mode: str) -> tuple[int, int] | None:
    """A fresh (uid, gid) for the program when the parent is root and that user can read what
    the sandbox exposes (in rlimits mode, through the host's own folders), else None (the
    program runs as the parent's user, with no capabilities)."""
    if os.geteuid() != 0:
        return None
    exp = exposure()
    if not all(_world_readable(p, ancestors=mode == "rlimits") for p in exp.read_only):
        return None
    n = _ID_BASE + secrets.randbelow(_ID_SPAN)
    return n, n


def identity_files(uid: int, gid: int, home: str) -> dict[str, str]:
    """A minimal /etc/passwd and /etc/group for the sandbox (getpwuid finds its user)."""
    return {
        "passwd": f"root:x:0:0:root:/nonexistent:/nonexistent\n"
        f"sandbox:x:{uid}:{gid}:m3p sandbox:{home}:/nonexistent\n",
        "group": f"root:x:0:\nsandbox:x:{gid}:\n",
    }


# --------------------------------------------------------------------------------------------
# bubblewrap


SUPERVISOR_CAPS = ("CAP_SETUID", "CAP_SETGID", "CAP_KILL", "CAP_DAC_READ_SEARCH")


def bwrap_command(
    base: Path,
    workdir: Path,
    config: Path,
    ids: tuple[int, int] | None,
    exe: str | None = None,
) -> list[str]:
    """The bubblewrap command line that confines the supervisor (and so the runner): the
    exposure read-only, a private /tmp and /dev/shm on disk (`base`/tmp, `base`/shm), the
    working directory read-write, the config read-only, fresh /proc and /dev, every namespace
    but the user's, no capabilities (the supervisor keeps SUPERVISOR_CAPS when it is to switch
    to the sandbox's own user)."""
    exp = exposure()
    cmd = [
        exe or shutil.which("bwrap") or "bwrap",
        "--unshare-net",
        "--unshare-pid",
        "--unshare-ipc",
        "--unshare-uts",
        "--unshare-cgroup-try",
        "--hostname",
        "sandbox",
        "--die-with-parent",
        "--new-session",
        "--cap-drop",
        "ALL",
    ]
    if ids is not None:
        for cap in SUPERVISOR_CAPS:
            cmd += ["--cap-add", cap]
    cmd += ["--proc", "/proc", "--dev", "/dev", "--bind", str(base / "tmp"), "/tmp"]
    cmd += ["--bind", str(base / "shm"), "/dev/shm"]
    mounts: list[tuple[str, list[str]]] = []
    for p in exp.read_only:
        mounts.append((p, ["--ro-bind", p, p]))
    for target, link in exp.symlinks:
        mounts.append((link, ["--symlink", target, link]))
    if ids is not None:
        for name in ("passwd", "group"):
            mounts.append((f"/etc/{name}", ["--ro-bind", str(base / "etc" / name), f"/etc/{name}"]))
    mounts.append((str(config), ["--ro-bind", str(config), str(config)]))
    mounts.append((str(workdir), ["--bind", str(workdir), str(workdir)]))
    made: set[str] = {"/", "/tmp", "/dev", "/proc", "/dev/shm"}
    for dest, op in sorted(mounts, key=lambda m: m[0]):
        parent = os.path.dirname(dest)
        chain = []
        while parent not in made and parent != "/":
            chain.append(parent)
            parent = os.path.dirname(parent)
        for d in reversed(chain):
            if not exp.covers(d):
                cmd += ["--perms", "0755", "--dir", d]
            made.add(d)
        cmd += op
        made.add(dest)
    cmd += ["--chdir", str(workdir), "--"]
    return cmd


@cache
def bwrap_available() -> bool:
    """Whether bubblewrap is installed and can confine a Python here the way the sandbox does
    (probed once per process: this interpreter started inside the sandbox's very binds)."""
    exe = shutil.which("bwrap")
    if exe is None:
        return False
    base = Path(tempfile.mkdtemp(prefix="m3p-bwrap-probe-")).resolve()
    try:
        for d in ("work", "tmp", "shm"):
            (base / d).mkdir()
        config = base / "probe.json"
        config.write_text("{}")
        cmd = bwrap_command(base, base / "work", config, None, exe)
        cmd += [sys.executable, "-I", "-S", "-c", "pass"]
        done = subprocess.run(cmd, capture_output=True, timeout=20, stdin=subprocess.DEVNULL)
        return done.returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False
    finally:
        shutil.rmtree(base, ignore_errors=True)


# --------------------------------------------------------------------------------------------
# seccomp

_AUDIT_ARCH_X86_64 = 0xC000003E
_X32_BIT = 0x40000000
_SECCOMP_RET_KILL_PROCESS = 0x80000000
_SECCOMP_RET_ERRNO = 0x00050000
_SECCOMP_RET_ALLOW = 0x7FFF0000
_EPERM, _ENOSYS = 1, 38
_CLONE_NAMESPACES = (
    0x00020000  # CLONE_NEWNS
    | 0x02000000  # CLONE_NEWCGROUP
    | 0x04000000  # CLONE_NEWUTS
    | 0x08000000  # CLONE_NEWIPC
    | 0x10000000  # CLONE_NEWUSER
    | 0x20000000  # CLONE_NEWPID
    | 0x40000000  # CLONE_NEWNET
)

# x86_64 numbers of the refused calls
SECCOMP_DENIED_X86_64 = {
    "shmget": 29,
    "ptrace": 101,
    "syslog": 103,
    "uselib": 134,
    "personality": 135,
    "vhangup": 153,
    "modify_ldt": 154,
    "pivot_root": 155,
    "_sysctl": 156,
    "adjtimex": 159,
    "chroot": 161,
    "acct": 163,
    "settimeofday": 164,
    "mount": 165,
    "umount2": 166,
    "swapon": 167,
    "swapoff": 168,
    "reboot": 169,
    "sethostname": 170,
    "setdomainname": 171,
    "iopl": 172,
    "ioperm": 173,
    "init_module": 175,
    "delete_module": 176,
    "quotactl": 179,
    "lookup_dcookie": 212,
    "clock_settime": 227,
    "kexec_load": 246,
    "add_key": 248,
    "request_key": 249,
    "keyctl": 250,
    "unshare": 272,
    "perf_event_open": 298,
    "fanotify_init": 300,
    "name_to_handle_at": 303,
    "open_by_handle_at": 304,
    "clock_adjtime": 305,
    "setns": 308,
    "process_vm_readv": 310,
    "process_vm_writev": 311,
    "kcmp": 312,
    "finit_module": 313,
    "memfd_create": 319,
    "kexec_file_load": 320,
    "bpf": 321,
    "userfaultfd": 323,
    "io_uring_setup": 425,
    "io_uring_enter": 426,
    "io_uring_register": 427,
    "open_tree": 428,
    "move_mount": 429,
    "fsopen": 430,
    "fsconfig": 431,
    "fsmount": 432,
    "fspick": 433,
    "pidfd_getfd": 438,
    "mount_setattr": 442,
    "quotactl_fd": 443,
    "memfd_secret": 447,
}
_CLONE_X86_64, _CLONE3_X86_64 = 56, 435


def seccomp_filter() -> bytes | None:
    """The filter as a classic BPF program (struct sock_filter[]), or None where it is not
    written for this machine (only x86_64 is)."""
    if platform.machine() not in ("x86_64", "AMD64"):
        return None
    LD, JEQ, JGE, JSET, RET = 0x20, 0x15, 0x35, 0x45, 0x06
    prog: list[tuple[int, object, object, int]] = [
        (LD, 0, 0, 4),  # seccomp_data.arch
        (JEQ, 1, 0, _AUDIT_ARCH_X86_64),
        (RET, 0, 0, _SECCOMP_RET_KILL_PROCESS),
        (LD, 0, 0, 0),  # seccomp_data.nr
        (JGE, "eperm", 0, _X32_BIT),
    ]
    for nr in sorted(SECCOMP_DENIED_X86_64.values()):
        prog.append((JEQ, "eperm", 0, nr))
    prog += [
        (JEQ, "clone", 0, _CLONE_X86_64),
        (JEQ, "enosys", 0, _CLONE3_X86_64),  # glibc falls back to clone, whose flags we see
        (RET, 0, 0, _SECCOMP_RET_ALLOW),
        ("clone", None, None, 0),
        (LD, 0, 0, 16),  # args[0], low 32 bits: the clone flags
        (JSET, "eperm", 0, _CLONE_NAMESPACES),
        (RET, 0, 0, _SECCOMP_RET_ALLOW),
        ("eperm", None, None, 0),
        (RET, 0, 0, _SECCOMP_RET_ERRNO | _EPERM),
        ("enosys", None, None, 0),
        (RET, 0, 0, _SECCOMP_RET_ERRNO | _ENOSYS),
    ]
    labels: dict[str, int] = {}
    code: list[tuple[int, object, object, int]] = []
    for ins in prog:
        if isinstance(ins[0], str):
            labels[ins[0]] = len(code)
        else:
            code.append(ins)
    out = bytearray()
    for i, (op, jt, jf, k) in enumerate(code):

        def rel(t, i=i) -> int:
            return labels[t] - i - 1 if isinstance(t, str) else int(t)

        out += int(op).to_bytes(2, "little") + bytes([rel(jt), rel(jf)])
        out += int(k).to_bytes(4, "little")
    return bytes(out)


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]


class Seccomp:
    """A filter made ready before fork, so that `install` (in the child, before exec) only
    calls prctl."""

    def __init__(self, program: bytes) -> None:
        self._buf = ctypes.create_string_buffer(program, len(program))
        self._prog = _SockFprog(len(program) // 8, ctypes.addressof(self._buf))
        self._libc = ctypes.CDLL(None, use_errno=True)

    def install(self) -> None:
        PR_SET_SECCOMP, SECCOMP_MODE_FILTER = 22, 2
        if self._libc.prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, ctypes.byref(self._prog), 0, 0):
            err = ctypes.get_errno()
            raise OSError(err, f"seccomp: {os.strerror(err)}")


# --------------------------------------------------------------------------------------------
# Landlock (the rlimits mode's file system wall)

_LL_CREATE, _LL_ADD_RULE, _LL_RESTRICT = 444, 445, 446  # the same on every architecture
_LL_VERSION = 1
_LL_RULE_PATH_BENEATH = 1
_FS_EXECUTE, _FS_WRITE_FILE, _FS_READ_FILE, _FS_READ_DIR = 1, 2, 4, 8
_FS_MAKE_CHAR, _FS_MAKE_BLOCK = 1 << 6, 1 << 11
_FS_REFER, _FS_TRUNCATE, _FS_IOCTL_DEV = 1 << 13, 1 << 14, 1 << 15
_FILE_RIGHTS = _FS_EXECUTE | _FS_WRITE_FILE | _FS_READ_FILE | _FS_TRUNCATE | _FS_IOCTL_DEV
_NET_ALL = 1 | 2  # bind and connect TCP
_SCOPE_ALL = 1 | 2  # abstract unix sockets and signals outside the domain


class _RulesetAttr(ctypes.Structure):
    _fields_ = [
        ("handled_access_fs", ctypes.c_uint64),
        ("handled_access_net", ctypes.c_uint64),
        ("scoped", ctypes.c_uint64),
    ]


class _PathBeneath(ctypes.Structure):
    _pack_ = 1
    _fields_ = [("allowed_access", ctypes.c_uint64), ("parent_fd", ctypes.c_int32)]


def _syscall():
    libc = ctypes.CDLL(None, use_errno=True)
    libc.syscall.restype = ctypes.c_long
    return libc


@cache
def landlock_abi() -> int:
    """The kernel's Landlock ABI version (0 where there is none)."""
    try:
        r = _syscall().syscall(_LL_CREATE, None, ctypes.c_size_t(0), ctypes.c_uint32(_LL_VERSION))
    except (OSError, AttributeError):
        return 0
    return max(int(r), 0)


def landlock_ruleset(read: list[str], write: list[str], devices: list[str]) -> int | None:
    """A Landlock ruleset (its fd) that lets a process read (and execute) `read`, read and
    write `devices`, and do anything but make device nodes under `write`; nothing else of the
    file system, no TCP bind or connect (ABI 4), no signals or abstract unix sockets outside its
    domain (ABI 6). None where the kernel has no Landlock. The caller passes it to
    :func:`landlock_restrict` in the process to confine, and closes it."""
    abi = landlock_abi()
    if abi < 1:
        return None
    fs = (1 << 13) - 1
    if abi >= 2:
        fs |= _FS_REFER
    if abi >= 3:
        fs |= _FS_TRUNCATE
    if abi >= 5:
        fs |= _FS_IOCTL_DEV
    attr = _RulesetAttr(fs, _NET_ALL if abi >= 4 else 0, _SCOPE_ALL if abi >= 6 else 0)
    size = 8 if abi < 4 else (16 if abi < 6 else 24)
    libc = _syscall()
    rfd = int(libc.syscall(_LL_CREATE, ctypes.byref(attr), ctypes.c_size_t(size), 0))
    if rfd < 0:
        return None
    rules = [(p, _FS_READ_FILE | _FS_READ_DIR | _FS_EXECUTE) for p in read]
    rules += [(p, _FS_READ_FILE | _FS_WRITE_FILE | _FS_IOCTL_DEV) for p in devices]
    rules += [(p, fs & ~(_FS_MAKE_CHAR | _FS_MAKE_BLOCK | _FS_IOCTL_DEV)) for p in write]
    try:
        for path, rights in rules:
            try:
                fd = os.open(path, os.O_PATH | os.O_CLOEXEC)
            except OSError:
                continue
            try:
                if not stat.S_ISDIR(os.fstat(fd).st_mode):
                    rights &= _FILE_RIGHTS
                beneath = _PathBeneath(rights & fs, fd)
                if libc.syscall(_LL_ADD_RULE, rfd, _LL_RULE_PATH_BENEATH, ctypes.byref(beneath), 0):
                    err = ctypes.get_errno()
                    raise OSError(err, f"landlock_add_rule {path}: {os.strerror(err)}")
            finally:
                os.close(fd)
    except BaseException:
        os.close(rfd)
        raise
    return rfd


def landlock_restrict(ruleset_fd: int) -> None:
    """Confine the calling process (and all it starts) to the ruleset; needs no_new_privs."""
    libc = _syscall()
    if libc.syscall(_LL_RESTRICT, ruleset_fd, 0):
        err = ctypes.get_errno()
        raise OSError(err, f"landlock_restrict_self: {os.strerror(err)}")


# --------------------------------------------------------------------------------------------
# privileges


class _CapHeader(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]


class _CapData(ctypes.Structure):
    _fields_ = [
        ("effective", ctypes.c_uint32),
        ("permitted", ctypes.c_uint32),
        ("inheritable", ctypes.c_uint32),
    ]


def no_new_privs() -> None:
    """PR_SET_NO_NEW_PRIVS: no exec gains privileges (setuid files, file capabilities)."""
    if ctypes.CDLL(None, use_errno=True).prctl(38, 1, 0, 0, 0):
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS)")


def drop_capabilities() -> None:
    """Clear the effective, permitted and inheritable capability sets (with no_new_privs, an
    exec as root then gains none)."""
    libc = ctypes.CDLL(None, use_errno=True)
    header = _CapHeader(0x20080522, 0)
    data = (_CapData * 2)()
    if libc.capset(ctypes.byref(header), data):
        raise OSError(ctypes.get_errno(), "capset")


def become(uid: int, gid: int) -> None:
    """Switch to the sandbox's own user and group for good (no supplementary groups)."""
    os.setgroups([])
    os.setresgid(gid, gid, gid)
    os.setresuid(uid, uid, uid)


def die_with_parent() -> None:
    """PR_SET_PDEATHSIG SIGKILL (after any change of user, which clears it)."""
    ctypes.CDLL(None, use_errno=True).prctl(1, 9, 0, 0, 0)


def not_dumpable() -> None:
    """PR_SET_DUMPABLE 0: a process of the same user cannot ptrace this one or open its
    /proc files (its file descriptors, its memory)."""
    ctypes.CDLL(None, use_errno=True).prctl(4, 0, 0, 0, 0)
