"""``ttbi``: the command line. Thin: parses arguments and calls library functions.

Exit codes: 0 success, 2 bad input (scenario, arguments), 3 a run that failed (diverged),
130 interrupted. Results computed before a failure or an interrupt stay on disk.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

from . import scenario as scn


def _add_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help="override a scenario value (TOML syntax), repeatable")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="ttbi", description="Train–slab track–bridge "
                                 "interaction: runs, modes, scenario checks.")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="time-domain run; writes results.csv, summary.json, plots")
    _add_scenario(p)
    p.add_argument("--out", default=None, help="output folder (default: out/<scenario name>)")
    p.add_argument("--method", default="monolithic", choices=["monolithic"],
                   help="solution method (co-simulation through the FMUs: `ttbi cosim`)")

    p = sub.add_parser("modes", help="natural frequencies of the track–bridge model")
    _add_scenario(p)
    p.add_argument("-n", type=int, default=10, help="number of modes (default 10)")

    p = sub.add_parser("static", help="static support reactions with the train standing")
    _add_scenario(p)
    p.add_argument("--front", type=float, required=True,
                   help="x (m) of the first axle")

    p = sub.add_parser("validate", help="check a scenario; print it with defaults filled")
    _add_scenario(p)

    p = sub.add_parser("study", help="parameter studies (boundary-length: paper §3.3)")
    p.add_argument("kind", choices=["boundary-length"], help="which study")
    _add_scenario(p)
    p.add_argument("--lb", type=float, nargs="+", default=[10, 20, 30, 40, 50],
                   metavar="M", help="boundary lengths l_b (m), default 10 20 30 40 50")
    p.add_argument("--spans", type=float, nargs="+", default=[20.0, 32.6], metavar="M",
                   help="span lengths (m), default 20 32.6")
    p.add_argument("--out", default=None, help="output folder (default: out/study_<kind>)")

    from .compare import add_compare_arguments
    from .cosim import add_cosim_arguments

    p = sub.add_parser("cosim", help="co-simulation of Vehicle.fmu and TrackBridge.fmu "
                       "(fmpy master; builds the FMUs if needed)")
    add_cosim_arguments(p)
    p = sub.add_parser("compare", help="monolithic reference vs coupling schemes: "
                       "errors, iterations, wall time (compare.md, compare.json, plots)")
    add_compare_arguments(p)

    p = sub.add_parser("build-fmus", help="build Vehicle.fmu, TrackBridge.fmu and the SSP file",
                       add_help=False)
    p.add_argument("args", nargs=argparse.REMAINDER,
                   help="options of build_fmus.py (--scenario, --out, --force, ...; -h)")

    p = sub.add_parser("keys", help="print the scenario key reference (Markdown)")
    p.add_argument("--write", default=None, metavar="PATH", help="write it to a file")
    return ap


def _print_summary(summary: dict, out: Path, plot: Path | None) -> None:
    print(f"{'channel':<28} {'peak |value|':>14} {'unit':<7} {'at t (s)':>9}")
    print("-" * 62)
    shown = [n for n in summary["peaks"] if not n.endswith(".x")]
    if len(shown) > 40:  # long vehicle runs: the headline channels, the rest in summary.json
        shown = [n for n in shown if ".body." in n or n.startswith("wheelset1.")]
    for name in shown:
        p = summary["peaks"][name]
        print(f"{name:<28} {p['abs_max']:>14.6g} {p['unit']:<7} {p['time']:>9.4f}")
    print("-" * 62)
    print(f"DOFs {summary['dofs']}, steps {summary['steps']} of {summary['dt']:g} s, "
          f"wall time {summary['wall_time_s'] + summary.get('build_time_s', 0):.2f} s "
          f"({1e6 * summary['time_per_step_s']:.1f} µs/step)")
    print(f"results: {out / 'results.csv'}  summary: {out / 'summary.json'}")
    if plot:
        print(f"plots:   {plot}")


class _Failed(Exception):
    """A command that has printed why it failed; carries the exit code."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


def _guarded(out: Path, work):
    """``work()``, with a failed run (exit 3) or an interrupt (130) reported and turned into
    :class:`_Failed`; the results computed so far stay in ``out``."""
    from .run import RunError

    try:
        return work()
    except RunError as exc:
        print(f"error: run failed: {exc}; results so far are in {out}", file=sys.stderr)
        raise _Failed(3) from None
    except KeyboardInterrupt:
        print(f"interrupted; results so far are in {out}", file=sys.stderr)
        raise _Failed(130) from None


def _cmd_run(args: argparse.Namespace) -> int:
    from .plots import plot_histories, plot_vehicle
    from .run import run

    sc = scn.load(args.scenario, args.overrides)
    out = Path(args.out) if args.out else Path("out") / Path(args.scenario).stem
    summary = _guarded(out, lambda: run(sc, out, scenario_path=str(args.scenario)))
    plot = None
    if sc["output"]["plots"]:
        if summary["method"] == "rigid_track":
            plot = plot_vehicle(out)
        elif summary["method"] == "monolithic":
            plot = f"{plot_histories(out)}  {plot_vehicle(out)}"
        else:
            plot = plot_histories(out)
    _print_summary(summary, out, plot)
    return 0


def _cmd_modes(args: argparse.Namespace) -> int:
    from fmu_track_bridge.model import TrackBridgeModel

    sc = scn.load(args.scenario, args.overrides)
    model = TrackBridgeModel.from_params(sc)
    freqs, _, labels = model.modes(args.n)
    print(f"{'mode':>4} {'f (Hz)':>10}  dominant motion (kinetic energy share)")
    for i, (f, lab) in enumerate(zip(freqs, labels), start=1):
        print(f"{i:>4} {f:>10.4f}  {lab}")
    return 0


def _cmd_static(args: argparse.Namespace) -> int:
    from .run import static_response

    sc = scn.load(args.scenario, args.overrides)
    res = static_response(sc, args.front)
    for i, r in enumerate(res["reactions"], start=1):
        print(f"support {i}: {r:14.2f} N")
    print(f"sum of reactions {res['reaction_sum']:.2f} N; load on the bridge "
          f"{res['applied_load']:.2f} N")
    for i, w in enumerate(res["midspan_uz"], start=1):
        print(f"span {i} mid-span uz = {1e3 * w:.4f} mm")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    sc = scn.load(args.scenario, args.overrides)
    print(json.dumps(sc, indent=1))
    print(f"{args.scenario}: ok", file=sys.stderr)
    return 0


def _cmd_keys(args: argparse.Namespace) -> int:
    text = scn.render_docs()
    if args.write:
        Path(args.write).write_text(text + "\n", encoding="utf-8")
    else:
        print(text)
    return 0


def _cmd_study(args: argparse.Namespace) -> int:
    from .study import boundary_length_study, render_table

    raw = scn.apply_overrides(scn.read_toml(args.scenario), args.overrides)
    scn.validate(raw)
    out = Path(args.out) if args.out else Path("out") / "study_boundary_length"
    table = _guarded(out, lambda: boundary_length_study(raw, args.lb, args.spans, out,
                                                        str(args.scenario)))
    print(render_table(table))
    print(f"table: {out / 'boundary_length.md'}  plot: {out / 'boundary_length.png'}")
    return 0


def _cmd_cosim(args: argparse.Namespace) -> int:
    from .cosim import cmd_cosim

    return cmd_cosim(args)


def _cmd_compare(args: argparse.Namespace) -> int:
    from .compare import cmd_compare

    return cmd_compare(args)


def _cmd_build_fmus(args: argparse.Namespace) -> int:
    from .fmus import build_fmus_main

    return build_fmus_main(args.args)


_COMMANDS = {"build-fmus": _cmd_build_fmus, "cosim": _cmd_cosim, "compare": _cmd_compare,
             "run": _cmd_run, "modes": _cmd_modes,
             "static": _cmd_static, "validate": _cmd_validate, "study": _cmd_study,
             "keys": _cmd_keys}


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    warnings.simplefilter("default")
    warnings.formatwarning = lambda m, c, *a, **k: f"warning: {m}\n"
    try:
        return _COMMANDS[args.command](args)
    except scn.ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except _Failed as exc:
        return exc.code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
