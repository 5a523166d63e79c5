"""The ``rlverify`` command line: ``verify``, ``check``, ``train``, ``presets``, ``sweep``, ``report``
and ``evaluate``.

Each subcommand lives with the code it drives; this module only parses arguments and turns the errors
a user can cause into one line on stderr and a non-zero exit code.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from typing import Any

from rlverify._extras import missing_dependency
from rlverify._version import __version__
from rlverify.errors import RlverifyError


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def _folder(text: str) -> str:
    """A folder name that names something: an empty ``--out ""`` (an unset shell variable) would
    mean the current directory, and a run would write its files among the user's own."""
    if not text.strip():
        raise argparse.ArgumentTypeError(
            f"{text!r} names no folder (an unset variable?); give a folder's name"
        )
    return text


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return value


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    """The options ``train`` and ``sweep`` share."""
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="total environment steps (default: the preset's total_timesteps)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="change one config field of the preset, parsed by its type (e.g. gamma=0.9, "
        "hidden_sizes=64,64, max_grad_norm=None); repeatable",
    )
    parser.add_argument(
        "--eval-every",
        type=_positive_int,
        default=None,
        metavar="N",
        help="also evaluate the greedy policy every N steps, into evaluations.csv (the time it "
        "takes is not training time); default: only at the end",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rlverify",
        description="Verified reinforcement-learning building blocks: check the handout's DQN/DDPG "
        "equations, check your own implementation of them, and train the agents built from them.",
    )
    parser.add_argument("--version", action="version", version=f"rlverify {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    verify = commands.add_parser(
        "verify",
        help="cross-check rlverify.torch against the NumPy reference and print a table",
        description="Run the Hypothesis cross-check of every equation (or the named ones): the torch "
        "implementation against the NumPy reference, in float32 and float64.",
    )
    verify.add_argument(
        "names", nargs="*", metavar="NAME", help="equations to check (default: all)"
    )
    verify.add_argument(
        "--examples", type=_positive_int, default=100, help="examples per equation and dtype"
    )

    check = commands.add_parser(
        "check",
        help="check your own implementation of an equation, or a whole update step, against the "
        "reference",
        description="Drive MODULE:ATTR with rlverify's strategies and compare it with the reference; "
        "on a mismatch print the minimal input found and a diagnosis. --equation NAME checks one "
        "function (check_equation), --update ALGO a whole update step (check_update).",
    )
    check.add_argument(
        "target", metavar="MODULE:ATTR", help="a dotted module or a .py path, then the name"
    )
    what = check.add_mutually_exclusive_group(required=True)
    what.add_argument("--equation", metavar="NAME", help="which equation the function implements")
    what.add_argument(
        "--update",
        metavar="ALGO",
        help="which algorithm's update step the function is: dqn, double_dqn, ddpg, td3 or sac",
    )
    check.add_argument(
        "--backend",
        choices=("torch", "numpy"),
        default="torch",
        help="with --equation: what your function takes and returns, torch tensors or NumPy "
        "arrays (default: torch); a step is torch",
    )
    check.add_argument(
        "--examples",
        type=_positive_int,
        default=None,
        help="Hypothesis examples to try (per dtype with --equation) before it passes (default: "
        "200 with --equation, 100 with --update); more finds rarer bugs, slower",
    )
    check.add_argument(
        "--loss",
        choices=("mse", "huber"),
        default="mse",
        help="with --update: the TD loss the step minimises (default: mse; huber is "
        "Stable-Baselines3's DQN loss)",
    )
    check.add_argument(
        "--max-grad-norm",
        type=_positive_float,
        default=None,
        metavar="NORM",
        help="with --update: the gradient-norm clipping the step applies (default: none)",
    )
    check.add_argument(
        "--target-update",
        metavar="SPEC",
        default=None,
        help="with --update dqn or double_dqn: the target update the step makes inside itself, "
        "as tau=0.01, every=500 or tau=0.05,order=before (see TargetUpdate)",
    )
    check.add_argument(
        "--columns",
        action="store_true",
        help="the function takes [B, 1] columns (Stable-Baselines3's layout)",
    )
    check.add_argument(
        "--flags",
        choices=("bool", "float", "int"),
        default="bool",
        help="the dtype of the terminated and truncated flags it takes (default: bool)",
    )
    check.add_argument(
        "--done-mask",
        action="store_true",
        help="it takes the mask 1 - done instead of the done flags",
    )
    check.add_argument(
        "--deadline",
        type=_positive_float,
        default=10.0,
        metavar="SECONDS",
        help="longest one call of the function may take; a slower call fails the check "
        "(default: 10)",
    )
    check.add_argument(
        "--time-limit",
        type=_positive_float,
        default=600.0,
        metavar="SECONDS",
        help="longest the whole check may take, importing the function included; past it the "
        "check fails (default: 600)",
    )

    train = commands.add_parser(
        "train",
        help="train DQN, DDPG or SAC on a Gymnasium environment",
        description="Train the tuned preset for ENV_ID (or the defaults for another env) and write "
        "checkpoint.pt, metrics.csv, evaluations.csv, learning_curve.png and summary.json to the "
        "run folder.",
        epilog="Ctrl-C (or SIGTERM) stops after the current step and saves a resumable checkpoint; "
        "the same command with --resume then ends exactly as an uninterrupted run would. A "
        "checkpoint is also written every 10,000 steps. See a preset's fields with "
        "'rlverify presets ALGO ENV_ID'.",
    )
    train.add_argument("algo", choices=("dqn", "ddpg", "sac"), help="the agent: dqn, ddpg or sac")
    train.add_argument("env_id", metavar="ENV_ID", help="a Gymnasium env id, e.g. CartPole-v1")
    _add_run_options(train)
    train.add_argument("--seed", type=int, default=0, help="random seed of the run (default: 0)")
    train.add_argument(
        "--out",
        default=None,
        type=_folder,
        metavar="DIR",
        help="run folder (default: runs/ALGO-ENV_ID-seedSEED in the current directory)",
    )
    train.add_argument(
        "--resume", action="store_true", help="continue the run in the run folder's checkpoint"
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")

    presets = commands.add_parser(
        "presets",
        help="show the tuned presets and their fields",
        description="Without arguments, list the presets; with ALGO (and ENV_ID), print that "
        "preset's (or the defaults') fields, types, values and one-line docs. Any field can be "
        "changed with --set FIELD=VALUE on train and sweep.",
    )
    presets.add_argument(
        "algo", nargs="?", choices=("dqn", "ddpg", "sac"), help="the agent whose fields to print"
    )
    presets.add_argument(
        "env_id",
        nargs="?",
        metavar="ENV_ID",
        help="the env whose preset to print (else the defaults)",
    )

    sweep = commands.add_parser(
        "sweep",
        help="train many seeds (and environments) on Ray Tune and report with intervals",
        description="One Ray Tune trial per (ENV_ID, seed), each the run 'rlverify train' makes, in "
        "DIR/runs/ALGO-ENV_ID-seedK, one CPU each; then DIR/report.json, report.md and plots "
        "(IQM with bootstrap intervals, success rates with exact intervals). ALGO 'presets' runs "
        "the four tuned presets. A trial whose worker dies starts again from its last checkpoint; "
        "a sweep whose driver stopped continues with --resume. Needs pip install 'rlverify[sweep]'.",
    )
    sweep.add_argument(
        "algo",
        choices=("dqn", "ddpg", "sac", "presets"),
        metavar="ALGO",
        help="dqn, ddpg, sac, or presets (the four tuned presets of the regression tier)",
    )
    sweep.add_argument(
        "env_ids", nargs="*", metavar="ENV_ID", help="the envs to train on (none with presets)"
    )
    sweep.add_argument(
        "--seeds", required=True, metavar="SPEC", help="seeds like 0-9 or 0,3,7 (or 0-4,10)"
    )
    _add_run_options(sweep)
    sweep.add_argument(
        "--out",
        default=None,
        type=_folder,
        metavar="DIR",
        help="sweep folder (default: sweeps/ALGO-ENV_ID... in the current directory)",
    )
    sweep.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="join this Ray cluster (from 'ray start --head'); default: start a local Ray on "
        "this machine's cores",
    )
    sweep.add_argument(
        "--resume", action="store_true", help="continue the sweep in DIR: no finished run again"
    )
    sweep.add_argument(
        "--max-concurrent", type=_positive_int, default=None, metavar="N",
        help="at most N trials at once (default: one per free CPU)",
    )  # fmt: skip
    sweep.add_argument(
        "--storage",
        default=None,
        metavar="URI",
        help="Tune's storage path for checkpoints (default: DIR/tune); on a cluster whose nodes "
        "share no disk, a path or URI every node reaches",
    )
    sweep.add_argument(
        "--checkpoint-every", type=_positive_int, default=None, metavar="N",
        help="steps between two checkpoints of a trial, each handed to Tune (default: 10000)",
    )  # fmt: skip
    sweep.add_argument(
        "--require-threshold",
        action="store_true",
        help="exit 1, naming run and score, if any run misses its threshold",
    )
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")

    report = commands.add_parser(
        "report",
        help="rebuild a sweep's report from its run folders (no Ray needed)",
        description="Read DIR/runs/*/ and write DIR/report.json, report.md, curves.png, "
        "returns.png and profile.png; print the table.",
    )
    report.add_argument(
        "directory", type=_folder, metavar="DIR", help="a folder that 'rlverify sweep' wrote"
    )

    evaluate = commands.add_parser(
        "evaluate",
        help="evaluate a trained checkpoint",
        description="Load the checkpoint in DIR and print the mean ± std return of deterministic "
        "evaluation episodes.",
    )
    evaluate.add_argument(
        "directory", type=_folder, metavar="DIR", help="a run folder that 'rlverify train' wrote"
    )
    evaluate.add_argument(
        "--episodes",
        type=_positive_int,
        default=20,
        help="how many episodes to average (default: 20, as training's evaluations)",
    )
    evaluate.add_argument(
        "--seed",
        type=int,
        default=10_000,
        help="the first episode's reset seed; episode k resets with SEED + k (default: 10000, so "
        "the default gives the episodes training's evaluations use)",
    )
    return parser


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "verify":
        from rlverify.verify import verify_command

        return verify_command(args.names, examples=args.examples)
    if args.command == "check":
        from rlverify.testing.commands import check_command

        return check_command(
            args.target,
            equation=args.equation,
            update=args.update,
            backend=args.backend,
            examples=args.examples,
            deadline=args.deadline,
            time_limit=args.time_limit,
            loss=args.loss,
            max_grad_norm=args.max_grad_norm,
            target_update=args.target_update,
            columns=args.columns,
            flags=args.flags,
            done_mask=args.done_mask,
        )
    if args.command == "train":
        from rlverify.agents.commands import train_command

        return train_command(
            args.algo,
            args.env_id,
            seed=args.seed,
            steps=args.steps,
            out=args.out,
            resume=args.resume,
            progress=not args.no_progress,
            overrides=args.overrides,
            eval_every=args.eval_every,
        )
    if args.command == "sweep":
        from rlverify.sweep.engine import sweep_command

        return sweep_command(
            args.algo,
            args.env_ids,
            seeds=args.seeds,
            steps=args.steps,
            out=args.out,
            address=args.address,
            resume=args.resume,
            overrides=args.overrides,
            eval_every=args.eval_every,
            max_concurrent=args.max_concurrent,
            storage=args.storage,
            require_threshold=args.require_threshold,
            checkpoint_every=args.checkpoint_every,
            progress=not args.no_progress,
        )
    if args.command == "report":
        from rlverify.sweep.report import report_command

        return report_command(args.directory)
    if args.command == "presets":
        from rlverify.agents.commands import presets_command

        return presets_command(args.algo, args.env_id)
    from rlverify.agents.commands import evaluate_command

    return evaluate_command(args.directory, episodes=args.episodes, seed=args.seed)


class _Stopped(BaseException):
    """SIGTERM or SIGHUP where no command handles it (starting up, writing the last lines)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum: int, frame: object) -> None:
    del frame
    raise _Stopped(signum)


_ONE_LINE_SIGNALS = ("train", "evaluate", "report")
"""The commands that SIGTERM and SIGHUP stop in one line wherever their own handlers are not in
place: rlverify check and sweep manage their child processes on these signals themselves."""


@contextlib.contextmanager
def _stopped_in_one_line(command: str) -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`_Stopped` while the block runs (where they would end the
    process without a word); a signal the caller ignores (``nohup``) stays ignored."""
    previous: dict[int, Any] = {}
    if command in _ONE_LINE_SIGNALS and threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            signum = getattr(signal, name, None)
            if signum is not None and signal.getsignal(signum) is signal.SIG_DFL:
                previous[signum] = signal.signal(signum, _raise_stopped)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with _stopped_in_one_line(args.command):
            return _dispatch(args)
    except _Stopped as stopped:
        print(
            f"rlverify {args.command}: stopped by {signal.Signals(stopped.signum).name}",
            file=sys.stderr,
        )
        return 128 + stopped.signum
    except ModuleNotFoundError as error:
        missing = missing_dependency(error, args.command)
        if missing is None:
            raise
        print(f"rlverify {args.command}: error: {missing}", file=sys.stderr)
        return 2
    except RlverifyError as error:
        print(f"rlverify {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Ctrl-C where no command handles it (starting up, loading): one line, not a traceback.
        print(f"rlverify {args.command}: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT
    except BrokenPipeError:
        # The reader of the output went away (`| head`): stop as a command killed by SIGPIPE
        # would, quietly. Output still buffered for that pipe is dropped, so the interpreter's
        # last flush cannot fail again on the way out.
        _drop_stdout()
        return 128 + signal.SIGPIPE
    except OSError as error:
        # What the system refused and no command turned into a message of its own (a name too
        # long, a full disk, a permission): its one line, with the file it names.
        print(f"rlverify {args.command}: error: {error}", file=sys.stderr)
        return 1


def _drop_stdout() -> None:
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
