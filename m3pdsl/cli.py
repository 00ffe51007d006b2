"""`m3p`: check, format and describe missions (later: solve, export, bench).

Exit status: 0 success; 1 the mission has errors (diagnostics printed); 2 bad usage or a file
that cannot be read. `fmt --check` exits 1 when a file is not in canonical form.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from m3pdsl.compiler import run_front_end
from m3pdsl.compiler.printer import mission_to_text
from m3pdsl.diagnostics import render_all, to_json_obj
from m3pdsl.grammar.printer import format_mission
from m3pdsl.ir import models as ir

EXIT_OK = 0
EXIT_MISSION_ERROR = 1
EXIT_USAGE = 2


class _Usage(Exception):
    pass


def _read(path: str) -> tuple[str, str]:
    if path == "-":
        return sys.stdin.read(), "<stdin>"
    try:
        return Path(path).read_text(), path
    except OSError as err:
        raise _Usage(f"cannot read {path}: {err.strerror}") from None
    except UnicodeDecodeError:
        raise _Usage(f"cannot read {path}: it is not UTF-8 text") from None


def _summary(diags) -> str:
    errors = sum(d.is_error for d in diags)
    warnings = len(diags) - errors
    parts = []
    if errors:
        parts.append(f"{errors} error{'s' * (errors != 1)}")
    if warnings:
        parts.append(f"{warnings} warning{'s' * (warnings != 1)}")
    return ", ".join(parts)


def cmd_check(args) -> int:
    status = EXIT_OK
    report = []
    for path in args.files:
        source, name = _read(path)
        res = run_front_end(source, name)
        if not res.ok:
            status = EXIT_MISSION_ERROR
        if args.format == "json":
            report.append(
                {
                    "file": name,
                    "ok": res.ok,
                    "diagnostics": [to_json_obj(d, source, name) for d in res.diagnostics],
                    "ir": res.mission.model_dump(mode="json") if res.ok and args.emit_ir else None,
                }
            )
            continue
        if res.diagnostics:
            print(render_all(res.diagnostics, source, name), file=sys.stderr)
        if res.ok:
            agents = ", ".join(f"{a.name} ({a.modality})" for a in res.mission.agents)
            extra = f" ({_summary(res.diagnostics)})" if res.diagnostics else ""
            print(f"{name}: ok: {agents}{extra}")
            if args.emit_ir:
                print(res.mission.model_dump_json(indent=2))
        else:
            print(f"{name}: {_summary(res.diagnostics)}", file=sys.stderr)
    if args.format == "json":
        print(json.dumps(report if len(report) != 1 else report[0], indent=2))
    return status


def _format_source(source: str, name: str) -> tuple[str | None, object]:
    """Canonical text of a mission file, or of an IR JSON file; (None, result) when it has errors."""
    if name.endswith(".json"):
        try:
            mission = ir.Mission.model_validate_json(source)
        except ValueError as err:
            raise _Usage(f"{name} is not a valid mission IR: {err}") from None
        return mission_to_text(mission), None
    res = run_front_end(source, name)
    if res.tree is None:
        return None, res
    return format_mission(res.tree), res


def cmd_fmt(args) -> int:
    status = EXIT_OK
    for path in args.files:
        source, name = _read(path)
        text, res = _format_source(source, name)
        if text is None:
            print(render_all(res.diagnostics, source, name), file=sys.stderr)
            status = EXIT_MISSION_ERROR
            continue
        if args.check:
            if text != source:
                print(f"{name}: not formatted", file=sys.stderr)
                status = EXIT_MISSION_ERROR
        elif args.in_place and path != "-" and not name.endswith(".json"):
            if text != source:
                Path(path).write_text(text)
        else:
            sys.stdout.write(text)
    return status


def cmd_schema(args) -> int:
    text = json.dumps(ir.json_schema(), indent=2) + "\n"
    if args.out:
        Path(args.out).write_text(text)
    else:
        sys.stdout.write(text)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="m3p",
        description="Multi-modal motion planning missions compiled to mixed-integer programs.",
        epilog="exit status: 0 ok, 1 the mission has errors, 2 bad usage or unreadable file",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("check", help="parse and check missions; print diagnostics")
    p.add_argument("files", nargs="+", metavar="FILE", help="mission files (.m3p), or - for stdin")
    p.add_argument("--format", choices=("text", "json"), default="text", help="diagnostic format")
    p.add_argument("--emit-ir", action="store_true", help="also print the checked IR as JSON")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("fmt", help="print missions in canonical form (comments kept)")
    p.add_argument("files", nargs="+", metavar="FILE", help="mission files, IR .json files, or -")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("-i", "--in-place", action="store_true", help="rewrite the files")
    mode.add_argument("--check", action="store_true", help="exit 1 if a file is not formatted")
    p.set_defaults(func=cmd_fmt)

    p = sub.add_parser("schema", help="print the JSON Schema of the mission IR")
    p.add_argument("--out", metavar="FILE", help="write to FILE instead of stdout")
    p.set_defaults(func=cmd_schema)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except _Usage as err:
        print(f"m3p: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
