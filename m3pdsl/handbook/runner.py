"""Run a program in the paper's format: its text executed with the 24 handbook names in scope.

The paper's programs call the API without importing it (the LLM output imports only ``cvxpy``
and ``numpy``), so the namespace starts with exactly the handbook's ``__all__``. Each run gets a
fresh session; its run log (one line per handbook call, the paper's ``run_log.txt``) is in
:attr:`ProgramRun.calls` and, with `run_log`, in that file.

``python -m m3pdsl.handbook.runner PROGRAM.py [--run-log run_log.txt]`` runs a file (for a
sandboxed subprocess) and prints the calls and every solve's report as JSON on stdout (the
program's own output goes to stderr); a program that raises exits with status 1, its error
in the report.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import m3pdsl.handbook as handbook
from m3pdsl.handbook.session import Session, reset_session


@dataclass
class ProgramRun:
    namespace: dict[str, Any]
    session: Session

    @property
    def calls(self) -> list[str]:
        return list(self.session.calls)

    @property
    def last_solve(self) -> dict[str, Any] | None:
        return self.session.last_solve


def run_program(
    source: str, filename: str = "<program>", run_log: str | Path | None = None
) -> ProgramRun:
    """Execute `source` in a fresh session; exceptions of the program propagate."""
    session = reset_session(run_log)
    namespace: dict[str, Any] = {"__name__": "__main__", "__file__": filename}
    namespace.update({name: getattr(handbook, name) for name in handbook.__all__})
    exec(compile(source, filename, "exec"), namespace)
    return ProgramRun(namespace, session)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m m3pdsl.handbook.runner")
    parser.add_argument("program", type=Path)
    parser.add_argument("--run-log", type=Path, default=None)
    args = parser.parse_args(argv)
    source = args.program.read_text()
    report: dict[str, Any] = {"program": str(args.program)}
    code = 0
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)  # the program's prints and solver banners go to stderr, the report to stdout
    try:
        run = run_program(source, str(args.program), args.run_log)
        report.update(calls=run.calls, solves=run.session.solves, error=None)
    except Exception as exc:
        from m3pdsl.handbook.session import current

        report.update(
            calls=list(current().calls),
            solves=current().solves,
            error=f"{type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(),
        )
        code = 1
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
    json.dump(report, sys.stdout, indent=2, default=str)
    sys.stdout.write("\n")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
