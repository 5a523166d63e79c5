"""What a sweep prints while it runs: a line per finished trial, and a bar over all of them."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any


def progress_callback(
    total: int,
    finished: int,
    *,
    quiet: bool,
    on_start: Callable[[], None],
    max_failures: int,
) -> Any:
    """A Tune callback that prints one line per finished trial on stdout and keeps a bar over all
    ``total`` trials (``finished`` of them done before this start) on stderr; ``on_start`` is
    called as each trial's worker starts."""
    from ray import tune
    from tqdm import tqdm

    class Progress(tune.Callback):  # type: ignore[misc]
        """One line per finished trial on stdout, and a bar over all trials on stderr."""

        def __init__(self) -> None:
            self.done = finished
            self.bar = tqdm(
                total=total,
                initial=finished,
                unit="run",
                desc="sweep",
                file=sys.stderr,
                disable=quiet,
                dynamic_ncols=True,
            )

        def on_trial_complete(
            self, iteration: int, trials: list[Any], trial: Any, **info: Any
        ) -> None:
            del iteration, trials, info
            self.done += 1
            result = trial.last_result
            name = trial.config["trial"]["name"]
            if result.get("error"):
                self.bar.write(f"[{self.done}/{total}] {name}: failed: {result['error']}")
                self.bar.update(1)
                return
            score = f"{result.get('eval_mean_return', float('nan')):.2f}"
            reached = result.get("reached_threshold")
            verdict = (
                ""
                if reached is None
                else (" (threshold reached)" if reached else " (BELOW threshold)")
            )
            first = result.get("time_to_threshold_seconds")
            when = "" if first is None else f"; first at the threshold after {first:.1f} s"
            self.bar.write(
                f"[{self.done}/{total}] {name}: {score}{verdict} in "
                f"{result.get('train_seconds', 0.0):.1f} s of training{when}",
                file=sys.stdout,
            )
            self.bar.update(1)

        def on_trial_start(
            self, iteration: int, trials: list[Any], trial: Any, **info: Any
        ) -> None:
            del iteration, trials, trial, info
            on_start()  # the trial's worker is one more process to stop if the driver dies

        def on_trial_recover(
            self, iteration: int, trials: list[Any], trial: Any, **info: Any
        ) -> None:
            del iteration, trials, info
            self.bar.write(
                f"{trial.config['trial']['name']}: its worker stopped; starting it again from its last "
                f"checkpoint",
                file=sys.stderr,
            )

        def on_trial_error(
            self, iteration: int, trials: list[Any], trial: Any, **info: Any
        ) -> None:
            del iteration, trials, info
            self.bar.write(
                f"{trial.config['trial']['name']}: failed after {max_failures} restarts; see {trial.path}",
                file=sys.stderr,
            )

        def on_experiment_end(self, trials: list[Any], **info: Any) -> None:
            del trials, info
            self.bar.close()

    return Progress()
