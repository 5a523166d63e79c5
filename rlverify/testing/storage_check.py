"""The storage side's check: what a collection loop stored from :class:`ScriptedEnv`, against what
the env did.

:func:`check_storage` compares what your loop stored with the env's log: the observation, the
action, the reward, the next observation (the *final* one of an episode, not the next episode's
first), and the flag your target masks the bootstrap with, which must be ``terminated`` alone: set on
terminations (also at the time limit), clear on truncations. Given your update step too, it runs the
step on the batch you stored and judges it against the reference computed from the true
transitions: end to end, from ``env.step`` to the target your update uses.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from rlverify.errors import ConfigError
from rlverify.registry.steps.common import LIBRARIES, library_key
from rlverify.testing.scripted_env import ScriptedEnv, Transition

__all__ = ["StorageMismatch", "StorageProblem", "StorageReport", "check_storage"]


@dataclass(frozen=True)
class StorageProblem:
    """One stored row that is not what the env did."""

    bug: str
    title: str
    fix: str
    row: int
    evidence: str


_STORAGE_BUGS: dict[str, tuple[str, str]] = {
    "truncation_stored_as_terminal": (
        "stores a time-limit truncation as terminal (done = terminated or truncated): its target "
        "will not bootstrap",
        "store Gymnasium's terminated flag, not terminated or truncated (truncated goes in its own "
        "column, or nowhere)",
    ),
    "terminal_at_limit_stored_as_truncation": (
        "stores a terminal state reached at the time limit as a truncation: its target will "
        "bootstrap from a state after the end",
        "store terminated as the env returned it; never clear it because the time limit was hit",
    ),
    "termination_not_stored": (
        "does not store a termination: the target will bootstrap past the end of the episode",
        "store the terminated flag of the step that produced next_observation",
    ),
    "flag_on_wrong_step": (
        "stores a terminal flag on a step that did not end the episode (a flag from another step)",
        "store the flags env.step returned together with the next observation it returned",
    ),
    "final_observation_lost": (
        "stores the next episode's first observation as the next observation of an episode's last "
        "step (an auto-reset overwrote it)",
        "store the observation env.step returned (for a vector env, the final observation the "
        "auto-reset keeps: infos['final_obs'] in same-step mode), not the one after the reset",
    ),
    "wrong_next_observation": (
        "stores a next observation that is not the one env.step returned",
        "store next_obs from the same env.step call as the reward and the flags",
    ),
    "cross_episode_transition": (
        "stores a transition from an episode's final observation to the next episode's first "
        "one: Gymnasium's next-step auto-reset returns it, with reward 0, and it never happened",
        "skip the step after an episode ended (or use the vector env's same-step auto-reset and "
        "its final observation)",
    ),
    "unknown_transition": (
        "stores a transition the env never made",
        "check the order of the columns your buffer stores and returns",
    ),
    "reward_mismatch": (
        "stores a reward that is not the one env.step returned for this transition",
        "store the reward from the same env.step call as next_obs",
    ),
    "action_mismatch": (
        "stores an action that is not the one taken in this transition",
        "store the action passed to env.step, with the observation it was taken in",
    ),
}
"""Storage bugs, by identifier: (title, fix)."""

_LIBRARY_FIXES: dict[str, dict[str, str]] = {
    "truncation_stored_as_terminal": {
        "stable-baselines3": (
            "keep the replay buffer's handle_timeout_termination=True (its default; "
            "replay_buffer_kwargs=dict(handle_timeout_termination=True)): it stores "
            "infos[i]['TimeLimit.truncated'] as a timeout and samples dones · (1 − timeouts)"
        ),
        "cleanrl": (
            "store terminations alone: rb.add(obs, real_next_obs, actions, rewards, terminations, "
            "infos), not terminations | truncations"
        ),
    },
}
"""Storage bugs' fixes in a library's own terms, by identifier and library."""


@dataclass(frozen=True)
class StorageReport:
    """What :func:`check_storage` checked when the stored rows were right."""

    rows: int
    truncations: int
    """Rows cut by the time limit (these must bootstrap)."""
    terminations: int
    terminations_at_limit: int
    step: Any = None
    """The :class:`~rlverify.testing.UpdateReport` of the step, when one was given."""

    def __str__(self) -> str:
        text = (
            f"{self.rows} stored transitions agree with what the env did ({self.truncations} "
            f"truncated by the time limit, {self.terminations} terminated, "
            f"{self.terminations_at_limit} terminated at the limit)."
        )
        if self.step is not None:
            text += f"\nThe update step, run on them: {self.step}"
        return text


class StorageMismatch(AssertionError):
    """What a collection loop stored differs from what the env did, or the update step run on it
    does not match the reference computed from the true transitions.

    ``problems`` lists each wrong row (:class:`StorageProblem`); :attr:`bugs` their identifiers (and
    the step's, when the step failed on rows that were stored right); ``step_failure`` holds the
    step's :class:`~rlverify.testing.UpdateMismatch`, if any.
    """

    def __init__(self, problems: Sequence[StorageProblem], step_failure: Any = None) -> None:
        self.problems = tuple(problems)
        self.step_failure = step_failure
        super().__init__(self.report())

    @property
    def bugs(self) -> tuple[str, ...]:
        names = [p.bug for p in self.problems]
        if self.step_failure is not None:
            names += list(self.step_failure.bugs)
        return tuple(dict.fromkeys(names))

    def report(self) -> str:
        lines: list[str] = []
        if self.problems:
            kinds = dict.fromkeys(p.bug for p in self.problems)
            lines.append(
                f"{len(self.problems)} stored transitions are not what the env did "
                f"({len(kinds)} kind{'s' if len(kinds) > 1 else ''}):"
            )
            for bug in kinds:
                rows = [p for p in self.problems if p.bug == bug]
                first = rows[0]
                lines += [
                    f"  [{bug}] {first.title}",
                    f"    rows {', '.join(str(p.row) for p in rows[:8])}"
                    + (" ..." if len(rows) > 8 else "")
                    + f"; row {first.row}: {first.evidence}",
                    f"    fix: {first.fix}",
                ]
        if self.step_failure is not None:
            if lines:
                lines.append("")
            lines.append("The update step, run on the stored batch, against the true transitions:")
            lines += ["  " + line for line in str(self.step_failure).splitlines()]
        return "\n".join(lines)


def _scripted_envs(env: Any) -> list[ScriptedEnv]:
    """The scripted envs of ``env``: itself, a sequence of them, or a Gymnasium vector env's."""
    if isinstance(env, gym.Env) and isinstance(env.unwrapped, ScriptedEnv):
        return [env.unwrapped]
    if hasattr(env, "envs"):  # SyncVectorEnv keeps its envs in the process
        return _scripted_envs(list(env.envs))
    if isinstance(env, Iterable):
        found = [e for item in env for e in _scripted_envs(item)]
        if found:
            return found
    raise ConfigError(
        "env must be a ScriptedEnv (or a wrapper of one), a list of them, or a SyncVectorEnv of "
        f"them; got {type(env).__name__}"
    )


def _column(value: Any, name: str) -> NDArray[Any]:
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    array = np.asarray(value)
    if array.ndim == 2 and array.shape[1] == 1 and name != "observations":
        array = array[:, 0]
    return array


@dataclass
class _Rows:
    observations: NDArray[np.float64]
    actions: NDArray[Any]
    rewards: NDArray[np.float64]
    next_observations: NDArray[np.float64]
    terminated: NDArray[np.bool_]
    size: int = field(init=False)

    def __post_init__(self) -> None:
        self.size = int(self.rewards.shape[0])


def _rows(batch: Any, done_mask: bool) -> _Rows:
    columns = {
        name: _column(getattr(batch, name), name)
        for name in ("observations", "actions", "rewards", "next_observations", "terminated")
    }
    flags = np.asarray(columns["terminated"]).astype(np.float64) != 0.0
    return _Rows(
        observations=np.asarray(columns["observations"], dtype=np.float64),
        actions=columns["actions"],
        rewards=np.asarray(columns["rewards"], dtype=np.float64),
        next_observations=np.asarray(columns["next_observations"], dtype=np.float64),
        terminated=~flags if done_mask else flags,
    )


def _key(observation: NDArray[Any]) -> tuple[float, ...]:
    return tuple(float(x) for x in np.asarray(observation).reshape(-1))


def _problem(bug: str, row: int, evidence: str) -> StorageProblem:
    title, fix = _STORAGE_BUGS[bug]
    return StorageProblem(bug, title, fix, row, evidence)


def _judge_row(
    index: int,
    rows: _Rows,
    truth: Transition | None,
    finals: dict[tuple[float, ...], Transition],
    firsts: set[tuple[float, ...]],
) -> StorageProblem | None:
    s = rows.observations[index]
    if truth is None:
        final = finals.get(_key(s))
        if final is not None:
            return _problem(
                "cross_episode_transition",
                index,
                f"observation {_key(s)} is the final observation of episode {final.episode}",
            )
        return _problem("unknown_transition", index, f"no step started from observation {_key(s)}")
    if not np.allclose(np.asarray(rows.actions[index], dtype=np.float64), truth.action, atol=1e-6):
        return _problem(
            "action_mismatch", index, f"stored {rows.actions[index]!r}, taken {truth.action!r}"
        )
    if not np.isclose(rows.rewards[index], truth.reward, rtol=1e-6, atol=1e-6):
        return _problem(
            "reward_mismatch", index, f"stored {rows.rewards[index]!r}, returned {truth.reward!r}"
        )
    stored_next = rows.next_observations[index]
    if _key(stored_next) != _key(truth.next_observation):
        # Every first observation of an episode ends in t = 0, stepped or not.
        first = _key(stored_next)[-1] == 0.0 or _key(stored_next) in firsts
        bug = "final_observation_lost" if first else "wrong_next_observation"
        return _problem(
            bug,
            index,
            f"stored next observation {_key(stored_next)}, env.step returned "
            f"{_key(truth.next_observation)}",
        )
    stored = bool(rows.terminated[index])
    if stored == truth.terminated:
        return None
    where = f"episode {truth.episode}, step {truth.step}"
    if stored and truth.truncated:
        return _problem(
            "truncation_stored_as_terminal",
            index,
            f"{where} was truncated by the time limit, stored as terminated",
        )
    if stored:
        return _problem(
            "flag_on_wrong_step", index, f"{where} did not end the episode, stored as terminated"
        )
    if truth.truncated:
        return _problem(
            "terminal_at_limit_stored_as_truncation",
            index,
            f"{where} terminated at the time limit (both flags set), stored as not terminated",
        )
    return _problem(
        "termination_not_stored", index, f"{where} terminated, stored as not terminated"
    )


def _relabel(
    problems: list[StorageProblem], rows: _Rows, matched: Sequence[Transition | None]
) -> list[StorageProblem]:
    """Name what the rows together show. Flags set on steps that did not end an episode and missing
    on steps that did are one bug, flags stored one step off; a loop that never stores a termination
    has not singled out the ones at the time limit."""
    bugs = {p.bug for p in problems}
    stored_terminations = any(
        t is not None and t.terminated and not t.truncated and bool(rows.terminated[i])
        for i, t in enumerate(matched)
    )
    relabelled = []
    for p in problems:
        bug = p.bug
        if bug == "terminal_at_limit_stored_as_truncation" and not stored_terminations:
            bug = "termination_not_stored"
        if bug == "termination_not_stored" and "flag_on_wrong_step" in bugs:
            bug = "flag_on_wrong_step"
        relabelled.append(p if bug == p.bug else _problem(bug, p.row, p.evidence))
    order = {bug: index for index, bug in enumerate(dict.fromkeys(p.bug for p in relabelled))}
    if "flag_on_wrong_step" in order:
        order["flag_on_wrong_step"] = -1
    return sorted(relabelled, key=lambda p: (order[p.bug], p.row))


def check_storage(
    env: Any,
    batch: Any,
    *,
    done_mask: bool = False,
    algorithm: str | None = None,
    step: Callable[..., Any] | None = None,
    library: str | None = None,
    **update_options: Any,
) -> StorageReport:
    """Check what a collection loop stored from :class:`ScriptedEnv` against what the env did.

    Args:
        env: the :class:`ScriptedEnv` the loop ran (or a wrapper of it, a list of them, or a
            ``gymnasium.vector.SyncVectorEnv`` of them).
        batch: what the loop stored, with the fields of :class:`~rlverify.testing.Batch`
            (``observations``, ``actions``, ``rewards``, ``next_observations``, and in
            ``terminated`` the flag the target masks the bootstrap with); tensors or arrays, ``[B]``
            or ``[B, 1]`` columns, bool, int or float flags. ``truncated`` is not read.
        done_mask: ``terminated`` holds ``1 − terminated`` (a continuation mask).
        algorithm: with ``step``, the step's algorithm (``"dqn"``, ``"double_dqn"``, ``"ddpg"``).
        step: an update step (the contract of :func:`~rlverify.testing.check_update`); it is run
            on ``batch`` as stored and judged against the reference computed from the true
            transitions, with networks the kit draws.
        library: the library that stored the batch (``"stable-baselines3"``, ``"cleanrl"``,
            ...; as in :func:`~rlverify.testing.check_update`): a wrong row's fix is then given
            in that library's own terms where one is known.
        update_options: for the step: ``loss``, ``max_grad_norm``, ``optimizer`` as in
            :func:`~rlverify.testing.check_update`.

    Returns:
        A :class:`StorageReport` when every row is right (and the step, if given, agrees).

    Raises:
        StorageMismatch: with each wrong row and what it should have been, named.
        rlverify.errors.ConfigError: for an env that is not scripted, a batch without the rows
            the check needs (a truncation, a termination and a termination at the time limit), or
            ``step`` without ``algorithm``.
    """
    envs = _scripted_envs(env)
    rows = _rows(batch, done_mask)
    if rows.size == 0:
        raise ConfigError("batch is empty: collect some steps first")
    truths: dict[tuple[float, ...], Transition] = {}
    finals: dict[tuple[float, ...], Transition] = {}
    firsts: set[tuple[float, ...]] = set()
    for scripted in envs:
        for t in scripted.log:
            truths[_key(t.observation)] = t
            if t.step == 1:
                firsts.add(_key(t.observation))
            if t.terminated or t.truncated:
                finals[_key(t.next_observation)] = t
    matched = [truths.get(_key(rows.observations[i])) for i in range(rows.size)]
    problems = [
        p
        for i in range(rows.size)
        if (p := _judge_row(i, rows, matched[i], finals, firsts)) is not None
    ]
    problems = _relabel(problems, rows, matched)
    known = [t for t in matched if t is not None]
    counts = {
        "truncations": sum(t.truncated and not t.terminated for t in known),
        "terminations": sum(t.terminated and not t.truncated for t in known),
        "terminations_at_limit": sum(t.terminated and t.truncated for t in known),
    }
    missing = [name for name, count in counts.items() if count == 0]
    if missing and not problems:
        raise ConfigError(
            f"the stored batch has no {', no '.join(m.replace('_', ' ') for m in missing)}: "
            "run the loop for more steps (the default script has each within 13 steps) and store "
            "every transition"
        )
    if library is not None:
        key = library_key(library) if isinstance(library, str) else None
        if key is None:
            raise ConfigError(
                f"library must be one of {', '.join(repr(name) for name in LIBRARIES)} or None, "
                f"got {library!r}"
            )
        problems = [replace(p, fix=_LIBRARY_FIXES.get(p.bug, {}).get(key, p.fix)) for p in problems]
    step_report = None
    step_failure = None
    if step is not None:
        if algorithm is None:
            raise ConfigError("check_storage needs algorithm= with step=")
        from rlverify.testing.update.storage import run_on_stored

        step_report, step_failure = run_on_stored(
            algorithm, step, batch, known if len(known) == rows.size else None, envs, update_options
        )
    if problems or step_failure is not None:
        raise StorageMismatch(problems, step_failure)
    return StorageReport(rows.size, step=step_report, **counts)
