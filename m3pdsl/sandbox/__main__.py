"""`python -m m3pdsl.sandbox (supervise|run) CONFIG.json [WORKDIR]`: the supervisor's and the
runner's entry points (WORKDIR is informational: it names the run in the process list)."""

from __future__ import annotations

import sys


def main(argv: list[str]) -> int:
    if len(argv) not in (2, 3) or argv[0] not in ("supervise", "run"):
        print(
            "usage: python -m m3pdsl.sandbox (supervise|run) CONFIG.json [WORKDIR]", file=sys.stderr
        )
        return 2
    if argv[0] == "supervise":
        from m3pdsl.sandbox.supervisor import supervise

        return supervise(argv[1])
    from m3pdsl.sandbox.child import run

    return run(argv[1])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
