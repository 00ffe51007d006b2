"""`m3p`: check, format, describe and solve missions.

Exit status: 0 success; 1 the mission has errors (diagnostics printed); 2 bad usage, a file that
cannot be read (missing, not a regular file, over its size limit, not UTF-8) or an output that
cannot be written (checked before any work; every file is written atomically, so a failed or
killed write leaves the old one). `fmt --check` exits 1 when a file is not in canonical form.
`solve` adds 3 infeasible (proved about the mission itself), 4 time limit without a solution
(the CLI stops a solve that runs past its limit by max(5 s, a quarter of the limit), lowering
included), 5 a solution that fails verification, 6 solver error or a mission this build cannot
lower, 7 no plan at the discretization used (the compiler refined what the mission left open;
the mission may still have a plan); `run-python` uses the same codes for a program.
`eval` exits 0 when its run completes, whatever the scores, and 2 on bad usage; so does
`compare`, whatever the difference.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
from pathlib import Path

from m3pdsl import fileio
from m3pdsl.compiler import run_front_end
from m3pdsl.diagnostics import render_all, to_json_obj
from m3pdsl.grammar.printer import format_mission
from m3pdsl.ir import models as ir

EXIT_OK = 0
EXIT_MISSION_ERROR = 1
EXIT_USAGE = 2
EXIT_INFEASIBLE = 3
EXIT_TIME_LIMIT = 4
EXIT_VERIFY_FAILED = 5
EXIT_SOLVER = 6
EXIT_NO_PLAN = 7


class _Usage(Exception):
    pass


def _read(path: str, limit: int = fileio.TEXT_LIMIT, what: str = "file") -> tuple[str, str]:
    """A file's text (`-`: stdin) and the name diagnostics give it; a file that is not a regular
    one, over `limit` bytes or not UTF-8 is a usage error (`fileio.read_text`)."""
    try:
        return fileio.read_text(path, limit, what), "<stdin>" if path == "-" else path
    except fileio.FileError as err:
        raise _Usage(str(err)) from None


def _output(path: str | None, **kw) -> None:
    """An output path checked before any work (`fileio.check_output`)."""
    if path is not None:
        try:
            fileio.check_output(path, **kw)
        except fileio.FileError as err:
            raise _Usage(str(err)) from None


def _output_dir(path: str, what: str = "output folder") -> None:
    try:
        fileio.check_output_dir(path, what)
    except fileio.FileError as err:
        raise _Usage(str(err)) from None


def _plot_suffixes() -> tuple[str, ...]:
    """The extensions matplotlib writes (png, pdf, svg, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(f".{k}" for k in sorted(FigureCanvasBase.get_supported_filetypes()))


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
    """Every file is checked, an unreadable one too: with `--format json` one record per file
    (`error` set for a file that could not be read), and exit 2 when some file could not be
    read, else 1 when some mission has errors."""
    status = EXIT_OK
    report = []
    for path in args.files:
        try:
            source, name = _read(path, what="mission")
        except _Usage as err:
            status = EXIT_USAGE
            if args.format == "json":
                name = "<stdin>" if path == "-" else path
                report.append(
                    {"file": name, "ok": False, "error": str(err), "diagnostics": [], "ir": None}
                )
            else:
                print(f"m3p: {err}", file=sys.stderr)
            continue
        res = run_front_end(source, name)
        if not res.ok:
            status = max(status, EXIT_MISSION_ERROR)
        if args.format == "json":
            report.append(
                {
                    "file": name,
                    "ok": res.ok,
                    "error": None,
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
    # an IR `.json` goes through the same checks as text (`run_front_end_ir`: validated,
    # printed, parsed back to the same IR), each diagnostic at its JSON path
    res = run_front_end(source, name)
    if res.tree is None:
        return None, res
    return format_mission(res.tree), res


def cmd_fmt(args) -> int:
    status = EXIT_OK
    if args.in_place:
        for path in args.files:
            if path != "-":
                _output(path, what="formatted file")
    for path in args.files:
        try:
            source, name = _read(path, what="mission")
        except _Usage as err:  # the other files are still formatted; exit 2 wins
            print(f"m3p: {err}", file=sys.stderr)
            status = EXIT_USAGE
            continue
        text, res = _format_source(source, name)
        if text is None:
            print(render_all(res.diagnostics, source, name), file=sys.stderr)
            status = max(status, EXIT_MISSION_ERROR)
            continue
        if args.check:
            if text != source:
                print(f"{name}: not formatted", file=sys.stderr)
                status = max(status, EXIT_MISSION_ERROR)
        elif args.in_place and path != "-" and not name.endswith(".json"):
            if text != source:
                _write(path, text)
        else:
            sys.stdout.write(text)
    return status


def _write(path: str, data: str) -> None:
    """`data` written to `path` atomically (`-`: stdout); a failed write is a usage error."""
    try:
        fileio.write_atomic(path, data)
    except fileio.FileError as err:
        raise _Usage(str(err)) from None


def cmd_schema(args) -> int:
    _output(args.out, stdout=True, what="schema")
    _write(args.out or "-", json.dumps(ir.json_schema(), indent=2) + "\n")
    return EXIT_OK


def _checked(path: str):
    """Read and check a mission, printing its diagnostics; (result, name), result None on errors."""
    source, name = _read(path, what="mission")
    res = run_front_end(source, name)
    if res.diagnostics:
        print(render_all(res.diagnostics, source, name), file=sys.stderr)
    return (res if res.ok else None), name


class _Expired(BaseException):
    """The solve ran past its time limit and the backstop's grace (`_backstop`); a
    BaseException, so that no `except Exception` on the way swallows it."""


def _grace(limit: float) -> float:
    return max(5.0, 0.25 * limit)


@contextlib.contextmanager
def _backstop(limit: float | None):
    """Raise `_Expired` in the main thread once `limit` seconds and a grace (`_grace`) have
    passed: the bound on a solve whose stages do not all watch the time limit (a lowering of
    very many obstacles ran for minutes under `--time-limit 10`). A SIGALRM, so it interrupts
    Python code, not one long call into a library; None (no limit), or not the main thread
    (the CLI called from a thread): no backstop."""
    if limit is None or threading.current_thread() is not threading.main_thread():
        yield
        return

    def expire(signum, frame):
        raise _Expired

    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, limit + _grace(limit))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _stage(tb) -> str:
    """What the solve was doing where `tb` (an `_Expired`'s traceback) was raised."""
    stage = "solving"
    while tb is not None:
        module = tb.tb_frame.f_globals.get("__name__", "")
        if module.startswith(("m3pdsl.compiler", "m3pdsl.geometry", "m3pdsl.primitives")):
            stage = "compiling the mission (lowering it to the MIP)"
        elif module.startswith("m3pdsl.verify"):
            stage = "verifying the plan"
        elif module.startswith(("m3pdsl.backends", "m3pdsl.model")):
            stage = "solving"
        tb = tb.tb_next
    return stage


def cmd_solve(args) -> int:
    import time

    from m3pdsl.backends import SolverError, Status
    from m3pdsl.backends.base import quiet_highs_banner
    from m3pdsl.compiler.lower import LoweringError
    from m3pdsl.pipeline import MissionSolution, mission_time_limit, solve_mission

    _output(args.json, stdout=True, what="JSON result")
    _output(args.plot, suffixes=_plot_suffixes() if args.plot else None, what="picture")
    res, name = _checked(args.file)
    if res is None:
        return EXIT_MISSION_ERROR
    quiet_highs_banner()
    limit = mission_time_limit(args.time_limit, res.mission.solve)
    t0 = time.perf_counter()
    try:
        with _backstop(limit):
            sol = solve_mission(
                res.mission,
                args.backend,
                args.solver,
                args.time_limit,
                args.gap,
                strategy=args.strategy,
            )
    except (SolverError, LoweringError) as err:
        print(f"m3p: {err}", file=sys.stderr)
        return EXIT_SOLVER
    except _Expired as err:
        took = time.perf_counter() - t0
        sol = MissionSolution(
            Status.TIME_LIMIT,
            f"the time limit ({limit:g} s) ran out while {_stage(err.__traceback__)}: stopped "
            f"at {took:.1f} s, {_grace(limit):g} s past it",
            times={"total": took},
        )
    # with `--json -` stdout carries the JSON alone; the account goes to stderr
    out = sys.stderr if args.json == "-" else sys.stdout
    times = ", ".join(f"{k} {v:.2f} s" for k, v in sol.times.items())
    obj = sol.result.objective if sol.result is not None else None
    head = f"{name}: {sol.status.value}" + (f", objective {obj:.6g}" if obj is not None else "")
    print(head, file=out)
    print(f"  {sol.message}", file=out)
    print(f"  times: {times}", file=out)
    if sol.verdict is not None:
        ok = sol.verdict.ok
        print("  verified: all checks passed" if ok else "  verification FAILED:", file=out)
        if not ok:
            print("    " + sol.verdict.summary().replace("\n", "\n    "), file=out)
    if args.json:
        _write(args.json, json.dumps(sol.to_json(), indent=2) + "\n")
    if args.plot:
        from m3pdsl.plot import plot_mission

        def draw(path: str) -> None:
            plot_mission(
                res.mission,
                regions=sol.lowered.regions if sol.lowered is not None else None,
                uav_paths=sol.paths or None,
                points=sol.points or None,
                **_plan_pictures(sol),
                title=f"{Path(name).stem}: {sol.status.value}",
                out=path,
            )

        try:
            fileio.write_with(args.plot, draw)
        except fileio.FileError as err:
            raise _Usage(str(err)) from None
        print(f"  picture: {args.plot}", file=out)
    if sol.status is Status.INFEASIBLE:
        return EXIT_INFEASIBLE
    if sol.status is Status.NO_PLAN:
        return EXIT_NO_PLAN
    if sol.status is Status.TIME_LIMIT:
        return EXIT_TIME_LIMIT
    if not sol.status.has_solution:
        return EXIT_SOLVER
    return EXIT_OK if sol.verified else EXIT_VERIFY_FAILED


def _plan_pictures(sol) -> dict:
    """The non-UAV parts of a solved plan in the shapes `plot_mission` draws."""
    plan = sol.plan
    if plan is None:
        return {}
    return {
        "arm_chains": {n: a.pivots for n, a in plan.arms.items()} or None,
        "footsteps": {
            n: [(tuple(p), "L" if i % 2 == 0 else "R") for i, p in enumerate(w.steps)]
            for n, w in plan.walks.items()
        }
        or None,
        "contacts": {
            n: [(tuple(p), tuple(v)) for p, v in zip(g.contacts, g.normals, strict=True)]
            for n, g in plan.grasps.items()
            if g.normals is not None
        }
        or None,
    }


def cmd_export(args) -> int:
    from m3pdsl.compiler.lower import LoweringError, lower

    out = Path(args.out)
    if out.suffix.lower() not in (".lp", ".mps"):
        raise _Usage(f"cannot tell the format of {out}: name it .lp or .mps")
    _output(args.out, what="model file")
    res, _ = _checked(args.file)
    if res is None:
        return EXIT_MISSION_ERROR
    try:
        lowered = lower(res.mission)
    except LoweringError as err:
        print(f"m3p: {err}", file=sys.stderr)
        return EXIT_SOLVER
    if lowered.infeasible is not None:
        print(f"m3p: nothing to export: {lowered.infeasible}", file=sys.stderr)
        return EXIT_INFEASIBLE
    write = lowered.model.write_lp if out.suffix.lower() == ".lp" else lowered.model.write_mps
    try:
        fileio.write_with(out, write)
    except fileio.FileError as err:
        raise _Usage(str(err)) from None
    stats = lowered.model.stats()
    print(f"{out}: {stats.num_vars} variables ({stats.num_binary} binary), {stats.num_rows} rows")
    return EXIT_OK


def cmd_solvers(args) -> int:
    from m3pdsl.backends import solver_table

    rows = [r.as_dict() for r in solver_table()]
    if args.format == "json":
        print(json.dumps(rows, indent=2, default=str))
        return EXIT_OK
    flags = ("lp", "milp", "qp", "miqp", "time_limit", "gap")
    head = ["backend", "solver", "available", *flags, "MIQP via"]
    table = [
        [
            r["backend"],
            r["solver"],
            str(getattr(r["availability"], "name", r["availability"])).lower(),
            *("yes" if r[f] else "-" for f in flags),
            r["miqp_strategy"],
        ]
        for r in rows
    ]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *table, strict=True)]
    for line in [head, *table]:
        print("  ".join(str(x).ljust(w) for x, w in zip(line, widths, strict=True)).rstrip())
    notes = [f"  {r['backend']}/{r['solver']}: {r['reason']}" for r in rows if r["reason"]]
    if notes:
        print("\nnot fully available:")
        print("\n".join(notes))
    return EXIT_OK


def cmd_run_python(args) -> int:
    from m3pdsl.sandbox import IsolationUnavailable, format_result, run_program

    program, _ = _read(args.file, what="program")  # regular files only, at most 16 MiB
    mission = None
    if args.mission:
        res, _ = _checked(args.mission)
        if res is None:
            return EXIT_MISSION_ERROR
        mission = res.mission
    try:
        result = run_program(program, mission, args.time_limit, args.memory, args.isolation)
    except (OSError, UnicodeDecodeError, ValueError, IsolationUnavailable) as err:
        raise _Usage(f"cannot run {args.file}: {err}") from None
    print(json.dumps(result, indent=2) if args.json else format_result(result, args.file))
    ver = result.get("verification")
    if result["status"] == "timeout":
        return EXIT_TIME_LIMIT
    if result["status"] != "ok":
        return EXIT_SOLVER
    if result["solve_status"] == "infeasible":  # re-established by the parent's own solve
        return EXIT_INFEASIBLE
    if result["solve_status"] == "unverified" or (ver is not None and not ver["ok"]):
        return EXIT_VERIFY_FAILED
    return EXIT_OK


def _time_limit(text: str) -> float | str:
    """`--time-limit`: positive seconds, or `none`."""
    if text.strip().lower() == "none":
        return "none"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not seconds: {text!r} (a number, or `none`)") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive seconds, got {text!r}")
    return value


def _names(text: str | None) -> list[str] | None:
    return None if text is None else [x.strip() for x in text.split(",") if x.strip()]


def _sizes(text: str | None) -> dict | None:
    """`grpo=100,eval=50,sft=20,ood=10` -> the split sizes `generate_bench` takes."""
    if text is None:
        return None
    out = {}
    for part in _names(text) or []:
        name, eq, value = part.partition("=")
        name = name.strip()
        if not eq or name not in ("grpo", "eval", "sft", "ood"):
            raise _Usage(f"--sizes {text!r}: give SPLIT=N items, SPLIT one of grpo, eval, sft, ood")
        try:
            out[name] = int(value)
        except ValueError:
            raise _Usage(f"--sizes {text!r}: {value!r} is not a count") from None
        if out[name] < 0:
            raise _Usage(f"--sizes {text!r}: counts are 0 or more")
    return out


def _executor_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """`--executor local|ray` and `--address`, as bench generate, bench oracle and eval take them."""
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help=f"where the {what} run: this host's processes (default) or a Ray cluster",
    )
    p.add_argument(
        "--address",
        metavar="HOST:PORT",
        help="the Ray cluster's head (with --executor ray; default: a running cluster found "
        "from this node (RAY_ADDRESS), else a local one)",
    )


@contextlib.contextmanager
def _executor_for(args, timeout: float | None = None):
    """The executor `--executor`/`--address` ask for (None for the local pool of bench
    generate and oracle, which keep their process pool)."""
    if args.executor == "local":
        if args.address is not None:
            raise _Usage("--address is for --executor ray")
        yield None
        return
    from m3pdsl.executors import RayExecutor

    try:
        ex = RayExecutor(args.workers, timeout, address=args.address)
    except (RuntimeError, ConnectionError, ValueError) as err:
        raise _Usage(f"--executor ray: {err}") from None
    try:
        yield ex
    finally:
        ex.close()


def cmd_bench_generate(args) -> int:
    from m3pdsl.bench.generate import generate_bench
    from m3pdsl.bench.parallel import using

    _output_dir(args.out)
    sizes = _sizes(args.sizes)
    shard = _shard(args.shard)
    try:
        with _executor_for(args) as ex, using(ex):
            manifest = generate_bench(
                args.out,
                args.seed,
                workers=args.workers,
                limit=args.limit,
                families=_names(args.families),
                splits=_names(args.splits),
                time_limit=args.time_limit,
                gap=args.gap,
                sizes=sizes,
                shard=shard,
                progress=sys.stderr.isatty(),
            )
    except ValueError as err:
        raise _Usage(str(err)) from None
    return EXIT_OK if not manifest["failed"] else EXIT_MISSION_ERROR


def _shard(text: str | None) -> tuple[int, int] | None:
    """`--shard K/N`: the K-th of N slices (1 <= K <= N), or None."""
    if text is None:
        return None
    k, sep, n = text.partition("/")
    if not sep or not k.strip().isdigit() or not n.strip().isdigit():
        raise _Usage(f"--shard wants K/N (e.g. 2/4), got {text!r}")
    k_i, n_i = int(k), int(n)
    if not 1 <= k_i <= n_i:
        raise _Usage(f"--shard wants 1 <= K <= N, got {text!r}")
    return k_i, n_i


def cmd_bench_oracle(args) -> int:
    from m3pdsl.bench.oracle import report, run_oracle

    if not Path(args.dir).is_dir():
        raise _Usage(f"cannot read {args.dir}: no such folder")
    _output(args.json, stdout=True, what="results")
    from m3pdsl.bench.parallel import using

    try:
        with _executor_for(args) as ex, using(ex):
            results = run_oracle(
                args.dir,
                args.split,
                workers=args.workers,
                time_limit=args.time_limit,
                programs=args.programs,
                progress=sys.stderr.isatty(),
            )
    except (ValueError, FileNotFoundError) as err:
        raise _Usage(str(err)) from None
    if args.json:
        _write(args.json, json.dumps(results, indent=2) + "\n")
    # with `--json -` stdout carries the JSON alone; the table goes to stderr
    log = print if args.json != "-" else lambda line: print(line, file=sys.stderr)
    return EXIT_OK if report(results, log) else EXIT_MISSION_ERROR


def cmd_eval(args) -> int:
    import os

    from m3pdsl.bench.oracle import load_samples
    from m3pdsl.evaluate.generators import GeneratorError, make_generator
    from m3pdsl.evaluate.harness import evaluate, evaluate_runs
    from m3pdsl.evaluate.report import markdown, write_report

    if not Path(args.bench).is_dir():
        raise _Usage(f"cannot read {args.bench}: no such folder")
    if args.format == "python":
        from m3pdsl.sandbox import bwrap_available

        if not bwrap_available():  # else every answer would score 0 for the want of a sandbox
            raise _Usage(
                "scoring Python answers runs them in the sandbox, which needs bubblewrap "
                "(install the Debian package `bubblewrap`)"
            )
    _output_dir(args.out)
    try:
        samples = load_samples(args.bench, args.split)
        examples = load_samples(args.bench, "sft")[: args.shots] if args.shots else []
    except (ValueError, FileNotFoundError) as err:
        raise _Usage(str(err)) from None
    if args.shots and len(examples) < args.shots:
        raise _Usage(f"{args.bench}/sft.jsonl has {len(examples)} samples, --shots {args.shots}")
    if args.families:
        wanted = set(_names(args.families))
        samples = [s for s in samples if s["family"] in wanted]
    if not samples:
        raise _Usage(f"no samples in {args.bench} split {args.split}")
    if args.runs < 1:
        raise _Usage(f"--runs {args.runs}: give 1 or more")
    if args.runs > 1 and args.temperature <= 0:
        raise _Usage(
            "--runs above 1 needs --temperature above 0: greedy runs give the same answers"
        )
    api_key = None
    if args.api_key_env:
        api_key = os.environ.get(args.api_key_env)
        if not api_key:
            raise _Usage(f"${args.api_key_env} is not set")
    try:
        generator = make_generator(
            args.model,
            args.format,
            api_key=api_key,
            served_model=args.served_model,
            grammar=args.grammar,
            max_new_tokens=args.max_new_tokens,
            temperature=args.temperature,
            top_p=args.top_p,
            seed=args.seed,
            batch_size=args.batch_size,
            concurrency=args.concurrency,
        )
        if args.executor == "local" and args.address is not None:
            raise _Usage("--address is for --executor ray")
        kw = dict(
            workers=args.workers,
            executor=args.executor,
            address=args.address,
            memory=None if args.worker_memory is None else args.worker_memory << 20,
            time_limit=args.time_limit,
            timeout=args.timeout,
            limit=args.limit,
            progress=sys.stderr.isatty(),
            examples=examples,
            environment=not args.no_environment,
        )
        if args.runs == 1:
            result = evaluate(samples, generator, args.format, **kw).to_json()
        else:
            seeds = range(args.seed, args.seed + args.runs)
            result = evaluate_runs(samples, generator, seeds, args.format, **kw)
    except (GeneratorError, ValueError) as err:
        raise _Usage(str(err)) from None
    result["config"]["bench"] = str(args.bench)
    result["config"]["split"] = args.split
    paths = write_report(result, args.out)  # a failed write: FileError, exit 2
    if args.json:
        print(json.dumps(result["metrics"], indent=2, default=str))
    else:
        print(markdown(result), end="")
        print(f"written: {paths['json']}, {paths['markdown']}, {paths['chart']}")
    return EXIT_OK


def cmd_compare(args) -> int:
    from m3pdsl.evaluate.compare import compare, text, validate

    docs = []
    for path in (args.a, args.b):
        raw, name = _read(path, fileio.DOCUMENT_LIMIT, "evaluation")
        try:
            docs.append(validate(fileio.load_json(raw, name), args.scope))
        except ValueError as err:  # FileError included
            msg = str(err)
            raise _Usage(msg if msg.startswith(f"{name}:") else f"{name}: {msg}") from None
    try:
        result = compare(docs[0], docs[1], args.scope)
    except ValueError as err:
        raise _Usage(f"cannot compare {args.a} and {args.b}: {err}") from None
    if args.json:
        print(json.dumps(result, indent=2, allow_nan=False))
    else:
        print(text(result, (args.a, args.b)), end="")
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

    p = sub.add_parser(
        "solve",
        help="solve a mission, verify the plan against its geometry",
        description="Compile a mission to one MIP, solve it, verify the solution.",
        epilog="exit status: 0 solved and verified, 1 the mission has errors, 2 bad usage, "
        "3 infeasible (proved about the mission), 4 time limit without a solution, "
        "5 verification failed, 6 solver error or a mission this build cannot lower, "
        "7 no plan at the discretization used (after refining what the mission left open)",
    )
    p.add_argument("file", metavar="FILE", help="mission file (.m3p), or - for stdin")
    p.add_argument(
        "--backend",
        choices=("cvxpy", "pyomo", "direct"),
        help="modelling layer (default direct: the arrays straight to the solver)",
    )
    p.add_argument("--solver", help="MIP solver (default highs); see `m3p solvers`")
    p.add_argument(
        "--time-limit",
        type=_time_limit,
        metavar="S",
        help="seconds for the whole solve, refinement included (default: the mission's, else "
        "60); `none` for no limit",
    )
    p.add_argument("--gap", type=float, help="relative MIP gap")
    p.add_argument(
        "--strategy",
        choices=("auto", "route", "gcs", "joint", "sequential"),
        help="auto (default): the compiler's routes through the safe regions give a plan (a "
        "convex QP), then the whole MIP gets a short search to improve it; route: the routes' "
        "plan only (the MIP only where they give none); gcs: route, each route chosen by "
        "Drake's graph of convex sets; joint: the whole MIP as the paper's programs pose it "
        "(the routes only where its search finds nothing); sequential: one agent at a time in the mission's order, "
        "each taking the earlier ones' interfaces as fixed",
    )
    p.add_argument("--plot", metavar="OUT.png", help="write a picture of the plan")
    p.add_argument("--json", metavar="OUT.json", help="write the result as JSON")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("export", help="write a mission's MIP as an LP or MPS file")
    p.add_argument("file", metavar="FILE", help="mission file (.m3p), or - for stdin")
    p.add_argument(
        "out", metavar="OUT", help="OUT.lp or OUT.mps (HiGHS, SCIP and Gurobi read both)"
    )
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "run-python",
        help="run a Python program in the paper's format in a sandbox",
        description="Run a program that calls the handbook's functions and CVXPY in a separate, "
        "limited process (bubblewrap; refused where it does not work, unless --isolation "
        "rlimits); report what it solved and, with --mission, verify its plan against the "
        "mission. The program's own claims are not trusted: an infeasible solve counts only when "
        "the sandbox re-solves the program's model with HiGHS and finds it infeasible too.",
        epilog="exit status: 0 ran (and verified, with --mission), 1 the mission has errors, "
        "2 bad usage (or bubblewrap unavailable), 3 the program's solve was infeasible "
        "(re-established), 4 time limit, 5 verification failed or not possible (an "
        "infeasibility the sandbox could not re-establish included), 6 the program failed "
        "(error, memory, killed, over a limit)",
    )
    p.add_argument("file", metavar="PROGRAM", help="Python program (.py), or - for stdin")
    p.add_argument("--mission", metavar="FILE", help="mission (.m3p) to verify the plan against")
    p.add_argument("--time-limit", type=float, default=60.0, metavar="S", help="seconds")
    p.add_argument("--memory", type=int, default=2048, metavar="MB", help="address space")
    p.add_argument(
        "--isolation",
        choices=("bwrap", "rlimits"),
        default="bwrap",
        help="bwrap (default: namespaces, only the interpreter, venv and package visible) or "
        "rlimits (weaker: no mount or PID namespace, Landlock where the kernel has it)",
    )
    p.add_argument("--json", action="store_true", help="print the whole result as JSON")
    p.set_defaults(func=cmd_run_python)

    p = sub.add_parser("bench", help="generate LLMM3P Bench; re-solve it with the oracle")
    bench = p.add_subparsers(dest="bench_command", required=True, metavar="BENCH_COMMAND")
    q = bench.add_parser(
        "generate",
        help="generate the benchmark's samples, each solved and verified",
        description="Write the paper's 1,316 samples (GRPO with its SFT subset, eval) and the "
        "held-out difficulty splits as JSONL, with a manifest; resumes an interrupted run.",
        epilog="exit status: 0 every sample made, 1 some sample had no acceptable draw, 2 bad usage",
    )
    q.add_argument("--out", required=True, metavar="DIR", help="output folder")
    q.add_argument("--seed", type=int, default=0, help="sample i depends on (seed, i) only")
    q.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    q.add_argument("--limit", type=int, metavar="N", help="the first N samples of each split")
    q.add_argument("--families", metavar="A,B", help="only these families (e.g. ik,multi-uav)")
    q.add_argument("--splits", metavar="A,B", help="only these splits (grpo, eval, ood_...)")
    q.add_argument(
        "--time-limit", type=float, default=10.0, metavar="S", help="per reference solve"
    )
    q.add_argument("--gap", type=float, default=0.01, help="relative MIP gap of the references")
    q.add_argument(
        "--sizes",
        metavar="SPLIT=N,...",
        help="split sizes (grpo, eval, sft, ood: each held-out split), e.g. grpo=100,eval=50",
    )
    q.add_argument(
        "--shard",
        metavar="K/N",
        help="make only the K-th of N contiguous slices of each split; the N shards' files, "
        "concatenated in shard order, are the whole bench's byte for byte",
    )
    _executor_arguments(q, "solves")
    q.set_defaults(func=cmd_bench_generate)
    q = bench.add_parser(
        "oracle",
        help="re-solve every sample; success rate per family",
        epilog="exit status: 0 every sample as expected, 1 some sample not, 2 bad usage",
    )
    q.add_argument("dir", metavar="DIR", help="a folder `m3p bench generate` wrote")
    q.add_argument("--split", help="one split file only (grpo, sft, eval, ood_...)")
    q.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    q.add_argument("--time-limit", type=float, default=60.0, metavar="S", help="per solve")
    q.add_argument(
        "--programs",
        action="store_true",
        help="also run each reference program in the sandbox and verify its plan",
    )
    q.add_argument("--json", metavar="OUT.json", help="write the per-sample results")
    _executor_arguments(q, "solves")
    q.set_defaults(func=cmd_bench_oracle)

    p = sub.add_parser(
        "eval",
        help="evaluate a model on the bench: API / Exec / SR per family, failure modes",
        description="Ask a model for each sample's answer (a local model folder, a PEFT adapter, "
        "an OpenAI-compatible endpoint such as vLLM, or the oracle's reference answers), score "
        "the answers with real solves (per-answer time limits; an answer that crashes or loops "
        "scores 0) and write results.json, results.md and per_family.png into --out. An answer "
        "without the <think>/<code> schema is asked for once more, as in the paper.",
        epilog="exit status: 0 the run completed (whatever the scores), 2 bad usage, a missing "
        "bench or model folder, a model that cannot be loaded, or an unreachable endpoint",
    )
    p.add_argument(
        "--model",
        required=True,
        metavar="oracle|DIR|URL",
        help="`oracle`, a model or adapter folder, or an http(s):// OpenAI-compatible endpoint",
    )
    p.add_argument(
        "--bench", required=True, metavar="DIR", help="a folder `m3p bench generate` wrote"
    )
    p.add_argument("--split", default="eval", help="split file (default eval)")
    p.add_argument("--format", choices=("dsl", "python"), default="dsl", help="answer format")
    p.add_argument("--families", metavar="A,B", help="only these families")
    p.add_argument("--limit", type=int, metavar="N", help="the first N samples only")
    p.add_argument("--shots", type=int, default=0, metavar="K", help="in-context examples (sft)")
    p.add_argument("--no-environment", action="store_true", help="leave the ENVIRONMENT block out")
    p.add_argument("--workers", type=int, default=2, help="scoring processes (default 2)")
    _executor_arguments(p, "scorings")
    p.add_argument(
        "--worker-memory",
        type=int,
        default=None,
        metavar="MB",
        help="address-space limit of each scoring process (default 4096, at most the free "
        "memory over the workers)",
    )
    p.add_argument("--time-limit", type=float, default=30.0, metavar="S", help="per solve")
    p.add_argument(
        "--timeout", type=float, metavar="S", help="per scoring, wall clock (default 2*limit+30)"
    )
    p.add_argument(
        "--grammar",
        action="store_true",
        help="constrain decoding to the answer grammar (dsl only; an endpoint gets it in "
        "vLLM's structured_outputs field, and answers it did not constrain are flagged)",
    )
    p.add_argument("--api-key-env", metavar="VAR", help="the endpoint's API key is in $VAR")
    p.add_argument("--served-model", metavar="NAME", help="model name at the endpoint")
    p.add_argument("--max-new-tokens", type=int, default=2048, metavar="N", help="per answer")
    p.add_argument("--temperature", type=float, default=0.0, help="0: greedy (default)")
    p.add_argument("--top-p", type=float, default=1.0, help="nucleus sampling")
    p.add_argument("--seed", type=int, default=0, help="sampling seed")
    p.add_argument(
        "--runs",
        type=int,
        default=1,
        metavar="N",
        help="with --temperature above 0: N runs (seeds --seed, +1, ...), each figure their "
        "mean with its standard deviation, as the paper reports (it uses 3 at 0.6)",
    )
    p.add_argument("--batch-size", type=int, metavar="N", help="answers generated at a time")
    p.add_argument("--concurrency", type=int, default=4, help="parallel requests to an endpoint")
    p.add_argument("--out", default="eval_results", metavar="DIR", help="output folder")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser(
        "compare",
        help="is B better than A? two evaluations of the same samples, with standard errors",
        description="Compare two evaluations of the same samples (the results.json of m3p eval, "
        "one run or several sampled ones, or training.demo_cpu's eval_*.json): each side's SR "
        "over its runs, the difference with the standard error from the runs' spread, and per "
        "sample: how many got better and worse, the mean per-sample difference and its "
        "standard error. A difference at least two standard errors from 0 is called resolved.",
        epilog="exit status: 0 compared (whatever the difference), 2 an unreadable file or "
        "evaluations of different samples",
    )
    p.add_argument("a", metavar="A", help="the baseline's results.json")
    p.add_argument("b", metavar="B", help="the candidate's results.json")
    p.add_argument(
        "--scope",
        choices=("single_modal", "multi_modal", "all"),
        default="single_modal",
        help="which samples (default single_modal)",
    )
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("solvers", help="list the solvers this machine has and what each can do")
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.set_defaults(func=cmd_solvers)

    p = sub.add_parser("schema", help="print the JSON Schema of the mission IR")
    p.add_argument("--out", metavar="FILE", help="write to FILE instead of stdout")
    p.set_defaults(func=cmd_schema)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (_Usage, fileio.FileError) as err:
        print(f"m3p: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
