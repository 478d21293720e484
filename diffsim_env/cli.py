"""The ``diffsim`` command line: ``simulate``, ``plan``, ``evaluate``, ``tune``, ``identify``,
``design``, ``active``, ``bench``, ``train``
(``python -m diffsim_env`` too).

Every command prints one clear line and exits non-zero on bad input, and writes its outputs
atomically: a failed run leaves no half-written files.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from diffsim_env import __version__, _core
from diffsim_env._staging import staged_outputs
from diffsim_env.evaluate import EVAL_EPISODES, EVAL_SEED0
from diffsim_env.extras import missing_extra

# The log writers live below the commands (diffsim_env.logs); still importable from here.
from diffsim_env.logs import (  # noqa: F401
    NO_COVARIANCE,
    check_finite_log,
    strict_json,
    write_log_csv,
)
from diffsim_env.problem import load_problem
from diffsim_env.simulator import Simulator


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``diffsim simulate: error: ...``, exit 2), no usage dump."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see --help)\n")


def _one_line(e: BaseException) -> str:
    """An exception as one line of text."""
    text = " ".join(str(e).split())
    return text or type(e).__name__


def _stages(items: Sequence[tuple[str, Callable[[], Any]]], quiet: bool) -> str | None:
    """Run named stages with a progress bar on a terminal. Written to a file or a CI log (where
    a bar becomes one line per update), a one-line summary is returned instead, for the caller
    to print once the outputs are in place: a run that fails prints its error alone."""
    import time

    from tqdm import tqdm

    tty = sys.stderr.isatty()
    t0 = time.perf_counter()
    with tqdm(total=len(items), disable=quiet or not tty, unit="step", leave=False) as bar:
        for name, fn in items:
            bar.set_description(name)
            fn()
            bar.update()
    if quiet or tty:
        return None
    names = ", ".join(name for name, _ in items)
    return f"  {len(items)} steps in {time.perf_counter() - t0:.1f} s ({names})"


def _progress(args: argparse.Namespace) -> Callable[[str], None]:
    """Progress lines (``... msg``) on a terminal; none with ``--quiet`` or in a log or pipe,
    so that a command that fails there prints its one error line alone."""
    if args.quiet or not sys.stderr.isatty():
        return lambda msg: None
    return lambda msg: print(f"... {msg}", file=sys.stderr)


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run a whole simulation and write its PDF report, MeshCat HTML, CSV log and JSON."""
    from diffsim_env.viz.meshcat_html import write_meshcat_html
    from diffsim_env.viz.report import feasibility, feasibility_warnings, write_simulation_pdf

    problem = load_problem(args.problem)
    name = args.output
    targets = {
        "pdf": f"visualize/{name}.pdf",
        "html": f"visualize/{name}.html",
        "csv": f"results/{name}.csv",
        "json": f"results/{name}.json",
    }
    out_dir = Path(args.out_dir)
    t0 = time.perf_counter()
    sim = Simulator(problem, seed=args.seed)
    # The law's predicted horizon (MPC's; none for the geometric law) at four ticks spread
    # over the episode, for the PDF.
    predictions = []
    at = {int(f * sim.n_ticks) for f in (0.1, 0.35, 0.6, 0.85)}
    while not sim.done:
        k = sim.k
        sim.tick()
        if k in at and len(sim.mpc_prediction):
            predictions.append((k, sim.mpc_prediction))
    metrics = sim.metrics()
    log = sim.log()
    check_finite_log(log, problem)
    title = f"{args.problem} (seed {args.seed})"
    with staged_outputs(out_dir, list(targets.values())) as paths:
        summary = {
            "problem": str(args.problem),
            "seed": args.seed,
            "metrics": metrics,
            "ticks": len(log["k"]),
            "files": {k: str(out_dir / v) for k, v in targets.items()},
            "diffsim_version": __version__,
            "problem_config": problem.to_dict(),
        }
        progress = _stages(
            [
                ("csv", lambda: write_log_csv(paths[targets["csv"]], log)),
                (
                    "pdf",
                    lambda: write_simulation_pdf(
                        paths[targets["pdf"]],
                        log,
                        sim.problem,
                        metrics,
                        title=title,
                        predictions=predictions,
                    ),
                ),
                (
                    "html",
                    lambda: write_meshcat_html(
                        paths[targets["html"]], log, problem, title=title, metrics=metrics
                    ),
                ),
                ("json", lambda: paths[targets["json"]].write_text(strict_json(summary))),
            ],
            args.quiet,
        )
    elapsed = time.perf_counter() - t0
    if progress is not None:
        print(progress, file=sys.stderr)
    for w in feasibility_warnings(feasibility(sim.problem)):
        print(f"warning: {w}", file=sys.stderr)
    if not args.quiet:
        print(
            f"{args.problem}: tracking_cost {metrics['tracking_cost']:.4f}, rms_pos "
            f"{metrics['rms_pos']:.4f} m, rms_heading {metrics['rms_heading']:.4f} rad, "
            f"final_error {metrics['final_error']:.4f} m, collided {metrics['collided']}"
            + _fallbacks(metrics)
            + f" ({metrics['ticks']} ticks, {elapsed:.1f} s)"
        )
        for v in targets.values():
            print(f"  wrote {out_dir / v}")
    return 0


def _fallbacks(metrics: dict[str, Any]) -> str:
    """What changes the meaning of a printed MPC figure: the ticks whose solve did not converge
    and took the geometric law's command (nothing when there were none)."""
    n = int(metrics.get("mpc_fallbacks", 0))
    return f", {n} MPC fallback{'s' if n != 1 else ''} (ticks on the geometric law)" if n else ""


def cmd_plan(args: argparse.Namespace) -> int:
    """Write the planner debug plot of a problem, without simulating."""
    from diffsim_env.viz.report import feasibility, feasibility_warnings, write_plan_pdf

    problem = load_problem(args.problem)
    target = f"visualize/{args.output}.pdf"
    out_dir = Path(args.out_dir)
    with staged_outputs(out_dir, [target]) as paths:
        pages = write_plan_pdf(paths[target], problem, title=str(args.problem))
    for w in feasibility_warnings(feasibility(problem)):
        print(f"warning: {w}", file=sys.stderr)
    if not args.quiet:
        print(f"wrote {out_dir / target} ({pages} pages)")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    """A trained policy against the default controller on the same held-out tasks."""
    from diffsim_env import evaluate  # a missing optional module is named by main()

    say = _progress(args)
    res = evaluate.evaluate(
        args.model,
        env_id=args.env,
        problem=args.problem,
        episodes=args.episodes,
        seed=args.seed,
        out_dir=args.out_dir,
        name=args.name,
        replay_episode=not args.no_replay,
        say=say,
        baselines=args.baseline,
    )
    print(evaluate.table(res))
    for f in res["files"].values():
        print(f"  wrote {f}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """Tune the gains (gradient descent or Optuna) over Monte-Carlo batches; held-out check."""
    from diffsim_env import tune  # a missing optional module is named by main()

    say = _progress(args)
    summary = tune.tune(
        problem=args.problem,
        trials=args.trials,
        realizations=args.realizations,
        sampler=args.sampler,
        seed=args.seed,
        storage=args.storage,
        study=args.study,
        timeout=args.timeout or None,
        output=args.output,
        heldout_seeds=args.heldout,
        cost=args.cost,
        progress=not args.quiet,
        say=say,
        filter=args.filter,
    )
    print(tune.table(summary))
    print(f"wrote {args.output}/tuned.yaml, trials.csv, convergence.pdf, summary.json")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Measure throughput against CartPole; write JSON and print a table."""
    from diffsim_env import bench

    if args.repeats < 1:
        raise CliError(f"--repeats must be >= 1, got {args.repeats}")
    if args.soak_steps < 0:
        raise CliError(f"--soak-steps must be >= 0, got {args.soak_steps}")
    say = _progress(args)
    res = bench.run(
        repeats=args.repeats, quick=args.quick, soak_steps=args.soak_steps, progress=say
    )
    bench.write(res, args.output)
    print(bench.table(res))
    print(f"wrote {args.output}")
    return 0


@contextlib.contextmanager
def _flags(*names: str) -> Iterator[None]:
    """An error that names one of ``names`` (``realizations: ...``) names its flag instead
    (``--realizations: ...``): the user's own spelling."""
    try:
        yield
    except (ValueError, TypeError) as e:
        text = _one_line(e)
        for n in names:
            if text.startswith(f"{n}:") or text.startswith(f"{n}["):
                raise CliError("--" + n.replace("_", "-") + text[len(n) :]) from e
        raise


def cmd_identify(args: argparse.Namespace) -> int:
    """Identify the true robot from experiment logs; write identified.yaml, summary.json, PDF."""
    from diffsim_env.identify import identify, write_outputs

    t0 = time.perf_counter()
    with _flags("params", "problem", "max_delay", "topics"):
        res = identify(
            args.problem,
            args.logs,
            args.params,
            args.validate,
            args.max_delay,
            topics=args.topics,
        )
    out = Path(args.output)
    names = ["identified.yaml", "identify.pdf", "summary.json"]
    command = " ".join(["diffsim", *args.argv])
    with staged_outputs(out, names) as paths:
        write_outputs(paths["summary.json"].parent, args.problem, res, command, t0)
    if not args.quiet:
        print(
            f"{'parameter':<22} {'estimate':>12} {'std':>10} {'95 % interval':>27} "
            f"{'robust std':>11}"
        )
        for n, e in res["estimates"].items():
            if n == "robot.delay_ticks":
                print(f"{n:<22} {e['value']:>12d} {'-':>10} {'profiled (integer)':>27}")
            elif e["std"] is None:
                print(f"{n:<22} {e['value']:>12.6g} {'-':>10} {'not identifiable':>27}")
            else:
                lo, hi = e["ci95"]
                robust = "-" if e["robust_std"] is None else f"{e['robust_std']:.3g}"
                print(
                    f"{n:<22} {e['value']:>12.6g} {e['std']:>10.3g}   [{lo:.6g}, {hi:.6g}] "
                    f"{robust:>11}"
                )
        val = res["validation_loss"]
        # What changes the meaning of the table is on the one summary line.
        caveats = []
        if res["at_bound"]:
            caveats.append(f"held at a bound of its range: {', '.join(res['at_bound'])}")
        if res["near_bound"]:
            caveats.append(f"interval past a bound: {', '.join(res['near_bound'])}")
        if not res["converged"]:
            caveats.append("not converged")
        if res["warnings"]:
            caveats.append(f"{len(res['warnings'])} warning(s) on stderr")
        print(
            f"loss {res['loss']:.4f}/measurement, residual rms {res['residual_rms']:.2f}"
            + (f", validation loss {val:.4f}" if val is not None else "")
            + f" ({res['iterations']} iterations, {res['wall_seconds']:.2f} s)"
            + ("; " + "; ".join(caveats) if caveats else "")
        )
        for n in names:
            print(f"  wrote {out / n}")
    if not res["converged"]:
        print(
            f"warning: the fit stopped after {res['iterations']} iterations without converging",
            file=sys.stderr,
        )
    for w in res["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    return 0


def cmd_design(args: argparse.Namespace) -> int:
    """Rank candidate experiments by information; write the best as a problem file."""
    from diffsim_env import design

    cands: Any = args.candidate_problems or args.candidates
    with _flags("params", "problem", "realizations", "candidates", "seed", "criterion"):
        res = design.rank(
            args.problem, cands, args.params, args.criterion, args.seed, args.realizations
        )
    out = Path(args.output)
    names = ["best.yaml", "ranking.csv", "summary.json"]
    command = " ".join(["diffsim", *args.argv])
    with staged_outputs(out, names) as paths:
        design.write_outputs(paths["summary.json"].parent, res, command)
    if not args.quiet:
        order = res["order"]
        show = order if len(order) <= 6 else [*order[:3], *order[-3:]]
        print(
            f"{'rank':>4}  {'candidate':<28} {res['criterion'] + '-score':>10}  "
            + "  ".join(f"{n.split('.')[-1]:>14}" for n in res["params"])
        )
        for i in show:
            rel = "  ".join(
                f"{v * 100:>13.3g}%" if np.isfinite(v) else f"{'no info':>14}"
                for v in res["rel_std"][i]
            )
            print(
                f"{order.index(i) + 1:>4}  {res['labels'][i]:<28} {res['scores'][i]:>10.2f}  {rel}"
            )
        warned = sum(1 for w in res["warnings"] if w)
        print(
            "(Cramér-Rao standard deviations relative to the values)"
            + (f"; {warned} candidate(s) with warnings on stderr" if warned else "")
        )
        for n in names:
            print(f"  wrote {out / n}")
    for i in res["order"]:
        for w in res["warnings"][i]:
            print(f"warning: {res['labels'][i]}: {w}", file=sys.stderr)
    return 0


#: The ``active_tune`` arguments as the command line spells them.
_ACTIVE_FLAGS = {
    "plant": "--plant",
    "problem": "--problem",
    "task": "--task",
    "budget": "--budget",
    "seed": "--seed",
    "criterion": "--criterion",
    "candidates": "--candidates",
    "realizations": "--realizations",
    "trials": "--trials",
    "cost": "--cost",
    "stop_below": "--stop-below",
    "plant_timeout": "--plant-timeout",
    "output": "--output",
    "overwrite": "--overwrite",
}


def cmd_active(args: argparse.Namespace) -> int:
    """The active-learning loop: experiments on the plant, identification, retuning."""
    from diffsim_env.active import ActiveError, PlantError, UnidentifiedError, active_tune

    say = _progress(args)
    try:
        s = active_tune(
            args.plant,
            args.problem,
            task=args.task,
            budget=args.budget,
            seed=args.seed,
            output=args.output,
            criterion=args.criterion,
            candidates=args.candidates,
            realizations=args.realizations,
            trials=args.trials,
            cost=args.cost,
            stop_below=args.stop_below,
            plant_timeout=args.plant_timeout,
            say=say,
            overwrite=args.overwrite,
            allow_unidentified=args.allow_unidentified,
            allow_mismatch=args.allow_mismatch,
        )
    except ActiveError as e:
        # The argument in the user's own spelling (--plant-timeout, not plant_timeout).
        flag = _ACTIVE_FLAGS.get(e.arg, e.arg)
        raise CliError(_one_line(f"{flag}: {e.message}")) from e
    except UnidentifiedError as e:
        for w in e.warnings:
            print(f"warning: {w}", file=sys.stderr)
        raise _kept(e, args.output) from e
    except (PlantError, OSError) as e:  # a plant that failed, a full disk in a round
        raise _kept(e, args.output) from e
    warnings = [
        f"round {r['round']}: {w}" for r in s["rounds"] for w in (r.get("warnings") or [])
    ] + list(s.get("plant_notes", []))
    if not args.quiet:
        names = ["wheel_radius", "base_diameter", "time_constant", "slip"]
        print(
            f"{'round':>5} {'exp.':>4}  "
            + " ".join(f"{n:>13}" for n in names)
            + f" {'noise x/y, th':>17} {'predicted cost':>22} {'true cost':>22}"
        )
        for r in s["rounds"]:
            est = r["estimates"]
            cells = " ".join(
                f"{est['robot.' + n]['value']:>13.5g}" if est else f"{'(model)':>13}" for n in names
            )
            noise = f"{r['noise'][1]:.3g}, {r['noise'][2]:.3g}" if r["noise"] else "(model)"
            pc = r["predicted_cost"]
            pred = f"{pc['mean']:.4g}" + (f" +- {pc['std']:.2g}" if pc["std"] else "")
            tc = r["true_cost"]
            true = "-" if tc is None else f"{tc['mean']:.4g}"
            if tc is not None and tc.get("collisions"):
                true += f" ({tc['collisions']} coll.)"
            print(
                f"{r['round']:>5} {r['experiments']:>4}  {cells} {noise:>17} {pred:>22} {true:>22}"
            )
        # What changes the meaning of the figures above is on the one summary line.
        caveats = []
        if warnings:
            caveats.append(f"{len(warnings)} warning(s) on stderr")
        tc = s["rounds"][-1]["true_cost"]
        if tc is not None and tc.get("collisions"):
            caveats.append(
                f"the deployed controller collided in {tc['collisions']} of the true-cost episodes"
            )
        extra = "; " + "; ".join(caveats) if caveats else ""
        print(f"stopped: {s['stopped']} ({s['wall_seconds']:.1f} s){extra}")
        if s["rounds"][-1]["true_cost"] is not None:
            print("(true cost: the deployed controller on the simulated plant, fresh seeds)")
        for n in ("tuned.yaml", "summary.json", "rounds.csv", "active.pdf", "experiments/"):
            print(f"  wrote {Path(args.output) / n}")
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0


def _kept(e: BaseException, output: str) -> CliError:
    """The error that stopped a run, saying where its finished rounds are, its notes kept
    (what was stopped of the plant, a final file that could not be written)."""
    # (the earlier run's files are removed before round 0: a summary there is this run's)
    kept = (Path(output) / "summary.json").is_file()
    where = f"the rounds before it are in {output}" if kept else "no round was finished"
    err = CliError(f"{_one_line(e)} ({where})")
    for note in getattr(e, "__notes__", []):
        err.add_note(note)
    return err


def _positive_int(text: str) -> int:
    v = _non_negative_int(text)
    if v == 0:
        raise argparse.ArgumentTypeError("must be >= 1")
    return v


def _integer(text: str) -> int:
    """An integer flag, its range left to the library (which names it with its documented
    limits) or to the types below."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _non_negative_int(text: str) -> int:
    v = _integer(text)
    if v < 0 or v >= 2**64:
        raise argparse.ArgumentTypeError(f"must be in [0, 2**64), got {v}")
    return v


def _output_name(text: str) -> str:
    if not text or "/" in text or os.sep in text or text in (".", ".."):
        raise argparse.ArgumentTypeError(f"must be a plain file name without '/', got {text!r}")
    return text


def _outputs(
    p: argparse.ArgumentParser, func: Any, output: str, output_help: str, *, quiet: str
) -> None:
    """A command's last arguments, ``--output`` and ``--quiet``, and its function."""
    p.add_argument("--output", default=output, help=output_help)
    p.add_argument("--quiet", action="store_true", help=quiet)
    p.set_defaults(func=func)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``diffsim``."""
    from diffsim_env import tune as tune_defaults  # the module (no optuna at import)

    parser = _Parser(prog="diffsim", description="Differential-drive robot simulator (Rust core).")
    parser.add_argument("--version", action="version", version=f"diffsim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def common(p: argparse.ArgumentParser, default_output: str) -> None:
        p.add_argument(
            "--problem", default="empty", help="bundled problem name or YAML path (default: empty)"
        )
        p.add_argument(
            "--output",
            default=default_output,
            type=_output_name,
            help=f"base name of the outputs (default: {default_output})",
        )
        p.add_argument(
            "--out-dir", default=".", help="directory holding visualize/ and results/ (default: .)"
        )
        p.add_argument("--quiet", action="store_true", help="no progress or summary")

    p = sub.add_parser(
        "simulate",
        help="run a whole simulation; write PDF, MeshCat HTML, CSV and JSON",
        description="Writes visualize/NAME.pdf, visualize/NAME.html, results/NAME.csv and "
        "results/NAME.json under --out-dir.",
    )
    common(p, "simulation_visualization")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="random seed (default: 0)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "plan",
        help="planner debug plot: path, heading, curvature, velocities, accelerations",
        description="Writes visualize/NAME.pdf under --out-dir without simulating.",
    )
    common(p, "plan")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser(
        "evaluate",
        help="a trained policy against static controllers on the same held-out tasks",
        description="Runs the policy, the problem's controller and each --baseline on "
        "--episodes tasks (seeds --seed, --seed + 1, ...); writes results/eval_NAME.{json,csv}, "
        "visualize/eval_NAME_comparison.pdf and a replay (visualize/eval_NAME_replay.{pdf,html}).",
    )
    p.add_argument(
        "--model",
        required=True,
        help="model.zip of a run (config.yaml beside it), or a bundled model: ppo_gains, ...",
    )
    p.add_argument("--env", help="environment id (must be the one the model was trained on)")
    p.add_argument("--problem", help="problem to evaluate on (default: the training problem)")
    p.add_argument(
        "--episodes", type=int, default=EVAL_EPISODES, help="held-out tasks (default: 10000)"
    )
    p.add_argument(
        "--baseline",
        nargs="+",
        metavar="NAME_OR_PATH",
        help="static controllers to compare with: the gains of bundled problems or problem "
        "files (default: the problem's bundled family X, X_tuned, X_mpc, all but the problem's own)",
    )
    p.add_argument("--seed", type=_non_negative_int, default=EVAL_SEED0, help="first task seed")
    p.add_argument("--out-dir", default=".", help="directory holding results/ and visualize/")
    p.add_argument("--name", help="base name of the outputs (default: the run name)")
    p.add_argument("--no-replay", action="store_true", help="skip the replay PDF and HTML")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "tune",
        help="tune the controller gains (gradient descent on exact derivatives, or Optuna: "
        "GP, TPE or CMA-ES, over batch_rollout)",
        description="Minimizes the mean tracking_cost over --realizations seeds (the same for "
        "every trial) and checks the result on --heldout fresh seeds. Writes DIR/tuned.yaml, "
        "DIR/trials.csv, DIR/convergence.pdf and DIR/summary.json.",
    )
    p.add_argument("--problem", default="tune_benchmark", help="problem (default: tune_benchmark)")
    p.add_argument(
        "--trials",
        type=int,
        default=100,
        help="trials this process runs, the opening design included (default: 100; for "
        "--sampler gradient one trial is one value-and-gradient evaluation)",
    )
    p.add_argument(
        "--realizations", type=int, default=64, help="noise realizations per trial (default: 64)"
    )
    p.add_argument(
        "--sampler",
        default=None,
        help=f"{', '.join(tune_defaults.SAMPLERS)} (default: {tune_defaults.DEFAULT_SAMPLER}; "
        f"{tune_defaults.STUDY_SAMPLER} for an MPC problem, which has no derivatives, and "
        "with --storage)",
    )
    p.add_argument("--seed", type=_non_negative_int, default=0, help="sampler and seed-set seed")
    p.add_argument(
        "--storage",
        help="Optuna RDB URL, e.g. sqlite:///study.db (shared studies; gp, tpe, cmaes only)",
    )
    p.add_argument("--study", help="study name (default: derived from the settings)")
    p.add_argument(
        "--timeout",
        type=float,
        default=tune_defaults.DEFAULT_TIMEOUT,
        help=f"stop starting trials this many seconds after the start (default: "
        f"{tune_defaults.DEFAULT_TIMEOUT:g}; 0: no limit)",
    )
    p.add_argument(
        "--cost",
        default="aligned",
        choices=["aligned", "legacy"],
        help="aligned: tracking_cost (default); legacy: tracking_cost_legacy, the pairing of "
        "the established implementation (pose against the reference one tick older)",
    )
    p.add_argument("--heldout", type=int, default=1000, help="held-out seeds (default: 1000)")
    p.add_argument(
        "--filter",
        action="store_true",
        help="tune the filter's process noise too (estimator.proc_pos_std, proc_theta_std; "
        "with gp, tpe or cmaes)",
    )
    _outputs(p, cmd_tune, "results/tune", "output directory", quiet="no progress")

    p = sub.add_parser(
        "identify",
        help="identify the true robot (r, L, tau, slip) from experiment logs, with intervals",
        description="Maximum likelihood from the logs' commands, encoder speeds and pose "
        "measurements only (never the true-pose columns), with exact Jacobians and the Fisher "
        "information. Writes DIR/identified.yaml (the problem with the identified robot and "
        "estimator model), DIR/summary.json and DIR/identify.pdf.",
    )
    p.add_argument(
        "logs",
        nargs="+",
        help="experiment logs: CSV (as diffsim simulate writes) or ROS 2 bags (.mcap, .db3, a "
        "bag directory)",
    )
    p.add_argument("--problem", required=True, help="the problem the experiments ran (sensors, dt)")
    p.add_argument("--validate", nargs="*", default=[], help="logs to score the fit on")
    p.add_argument(
        "--topics",
        metavar="ROLE=TOPIC,...",
        help="the bags' topic map: commands=TOPIC (Float64MultiArray [right, left] or Twist), "
        "wheels=TOPIC (JointState; right_joint=NAME, left_joint=NAME), pose=TOPIC "
        "(PoseStamped or Odometry); a role not given is the bag's one topic of its types",
    )
    known, default = _core.identify_parameters()  # the core's parameter registry
    also = " ".join(n for n in known if n not in default)
    p.add_argument(
        "--params", nargs="+", help=f"parameters (default: {' '.join(default)}; also {also})"
    )
    p.add_argument(
        "--max-delay",
        type=_non_negative_int,
        default=6,
        help="with robot.delay_ticks among --params: the largest actuation delay the profile "
        "tries, in ticks (default: 6)",
    )
    _outputs(p, cmd_identify, "results/identify", "output directory", quiet="no table")

    p = sub.add_parser(
        "design",
        help="rank candidate experiments by the information they carry; write the best",
        description="Candidates: N tracks drawn by the problem's randomize: section (robot and "
        "sensors kept), or listed problem files. Writes DIR/best.yaml, DIR/ranking.csv, "
        "DIR/summary.json.",
    )
    p.add_argument("--problem", required=True, help="problem with the current robot model")
    p.add_argument(
        "--candidates", type=_positive_int, default=50, help="random tracks (default: 50)"
    )
    p.add_argument("--candidate-problems", nargs="+", help="list candidate problem files instead")
    p.add_argument("--params", nargs="+", help="parameters (as for identify)")
    p.add_argument(
        "--criterion", default="D", choices=["D", "A", "E"], help="optimality (default: D)"
    )
    p.add_argument("--seed", type=_non_negative_int, default=0, help="first track seed")
    p.add_argument("--realizations", type=_positive_int, default=4, help="noise realizations")
    _outputs(p, cmd_design, "results/design", "output directory", quiet="no table")

    p = sub.add_parser(
        "active",
        help="active-learning gain tuning: design an experiment, run it, identify, retune",
        description="Each round chooses the next experiment among candidate tracks, runs it on "
        "the plant, identifies the robot and sensor noise from every log so far, retunes the "
        "gains for the task on the identified model and predicts the deployed controller's "
        "cost. Writes DIR/tuned.yaml (the controller to deploy), DIR/summary.json, "
        "DIR/rounds.csv, DIR/experiments/ and DIR/active.pdf. A failing plant: one line naming "
        "the round, exit 2, the finished rounds kept.",
    )
    p.add_argument(
        "--plant",
        required=True,
        help="a problem file (a simulated robot) or a command run as 'PLANT EXPERIMENT.yaml' "
        "that drives the track and prints the path of its log CSV as its last line",
    )
    p.add_argument("--problem", required=True, help="the starting belief (the nominal robot)")
    p.add_argument("--task", help="what the gains are for (default: the problem's own track)")
    p.add_argument("--budget", type=_integer, default=3, help="most experiments (default 3)")
    p.add_argument("--seed", type=_integer, default=0, help="the loop's seed")
    p.add_argument(
        "--criterion",
        default="C",
        choices=["C", "D", "random"],
        help="C: least predicted uncertainty of the tuned cost (default); D: D-optimal; random",
    )
    p.add_argument(
        "--candidates", type=_integer, default=16, help="candidate tracks per round (16)"
    )
    p.add_argument("--realizations", type=_integer, default=16, help="tuning realizations (16)")
    p.add_argument("--trials", type=_integer, default=40, help="tuner evaluations per round (40)")
    p.add_argument("--cost", default="aligned", choices=["aligned", "legacy"], help="the cost")
    p.add_argument(
        "--stop-below",
        type=float,
        default=None,
        help="stop when one more experiment is predicted to lower the cost's standard "
        "deviation by less than this fraction of the cost (default: use the whole budget)",
    )
    p.add_argument(
        "--plant-timeout",
        type=float,
        default=600.0,
        help="seconds a plant command may take per experiment (default 600, at most 86400)",
    )
    p.add_argument("--output", default="results/active", help="output directory")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a diffsim active run already in --output (only the files it wrote are "
        "removed first) instead of refusing",
    )
    p.add_argument(
        "--allow-unidentified",
        action="store_true",
        help="deploy a model whose parameters the logs do not pin down or whose fit did not "
        "converge (default: stop, exit 2)",
    )
    p.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="deploy a model that fails its model check (the logs are not what it would "
        "produce; default: stop, exit 2, naming the failed tests and what they suggest)",
    )
    p.add_argument("--quiet", action="store_true", help="no table")
    p.set_defaults(func=cmd_active)

    p = sub.add_parser(
        "bench",
        help="throughput of the core, the envs and the batch against CartPole (JSON + table)",
        description="Medians of several repeats, every comparison in the same run.",
    )
    p.add_argument("--repeats", type=_positive_int, default=5, help="repeats per measurement")
    p.add_argument(
        "--soak-steps",
        type=_non_negative_int,
        default=10_000_000,
        help="vector-env steps of the memory soak run (default: 10,000,000)",
    )
    p.add_argument("--quick", action="store_true", help="tiny workloads (a smoke test, no figures)")
    _outputs(p, cmd_bench, "results/bench.json", "JSON file to write", quiet="no progress")

    # Listed for --help only: main() hands `diffsim train ...` to diffsim_env.train's parser.
    sub.add_parser(
        "train", help="train a stable-baselines3 agent from a run config (the train extra)"
    )
    return parser


# ---- `diffsim train` and missing optional dependencies (one place for both) ----
def _train(argv: list[str]) -> int:
    from diffsim_env.train import main as train_main

    return train_main(argv)


class Terminated(BaseException):
    """SIGTERM or SIGHUP: raised in the main thread, so that every ``finally`` runs (a plant
    command's process group is stopped, the finished rounds' files are kept) before exit
    status 128 + the signal's number."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_terminated(signum: int, _frame: Any) -> None:
    raise Terminated(signum)


@contextlib.contextmanager
def _stop_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`Terminated` while the command runs (Ctrl-C already
    raises ``KeyboardInterrupt``); a signal the process was started ignoring (``nohup``) stays
    ignored, and the previous handlers come back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            old[sig] = signal.signal(sig, _raise_terminated)
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _notes(e: BaseException) -> str:
    """An exception's notes (what was stopped on the way out) as a suffix of its line."""
    notes = [_one_line(Exception(n)) for n in getattr(e, "__notes__", [])]
    return f" ({'; '.join(notes)})" if notes else ""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``diffsim`` console script."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["train"]:  # its own parser (diffsim_env.train)
        args = argparse.Namespace(command="train", func=lambda _: _train(argv[1:]))
    else:
        args = parser.parse_args(argv)
    args.argv = argv
    try:
        with _stop_signals():
            return int(args.func(args) or 0)
    except (CliError, ValueError, TypeError, OSError, RuntimeError, MemoryError) as e:
        # Bad input, an unwritable output, a diverged run: one line, exit 2.
        print(f"diffsim {args.command}: error: {_one_line(e)}{_notes(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(f"diffsim {args.command}: interrupted{_notes(e)}", file=sys.stderr)
        return 130
    except Terminated as e:
        print(f"diffsim {args.command}: terminated by {e}{_notes(e)}", file=sys.stderr)
        return 128 + e.signum
    except Exception as e:  # a bug: still one line, never a traceback
        if missing := missing_extra(e):
            print(f"diffsim {args.command}: error: {missing}", file=sys.stderr)
            return 2
        print(
            f"diffsim {args.command}: internal error: {type(e).__name__}: {_one_line(e)}",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
