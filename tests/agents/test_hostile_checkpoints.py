"""Hostile and malformed checkpoints: refused in one line, and never allowed to choose code to run.

A checkpoint may come from someone else. Loading one must not import a module it names, and every
field it holds is checked before it is used: a wrong type, a value out of range, a missing or an
unexpected key, a non-finite weight, each gives one :class:`~rlverify.errors.CheckpointError` line,
never another exception or a silently broken agent.
"""

from __future__ import annotations

import copy
import math
import os
import pickle
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from rlverify.agents import DDPG, DQN, DDPGConfig, DQNConfig
from rlverify.agents import checkpoint as ckpt
from rlverify.agents.commands import CHECKPOINT, load_agent
from rlverify.cli import main
from rlverify.errors import CheckpointError, RlverifyError

MARKER_MODULE = "rlverify_marker_env"
"""A module beside the run whose import writes a marker file: the proof that a file chose code."""


def _marker_module(folder: Path) -> Path:
    marker = folder / "imported.txt"
    (folder / f"{MARKER_MODULE}.py").write_text(
        f"from pathlib import Path\nPath({str(marker)!r}).write_text('imported')\n"
    )
    return marker


def _mid_episode_dqn(tmp_path: Path, tiny_dqn: DQNConfig) -> Path:
    """A DQN checkpoint stopped inside an episode, after some gradient steps."""
    agent = DQN("CartPole-v1", tiny_dqn, seed=1)
    agent.learn(600, callback=lambda current: current.num_timesteps < 237)
    assert agent.episode.length > 0
    folder = tmp_path / "run"
    folder.mkdir()
    agent.save(folder / CHECKPOINT)
    return folder / CHECKPOINT


def _mid_episode_ddpg(tmp_path: Path, tiny_ddpg: DDPGConfig) -> Path:
    agent = DDPG("Pendulum-v1", tiny_ddpg, seed=1)
    agent.learn(500, callback=lambda current: current.num_timesteps < 163)
    folder = tmp_path / "ddpg"
    folder.mkdir()
    agent.save(folder / CHECKPOINT)
    return folder / CHECKPOINT


def _rewrite(path: Path, change: Callable[[dict[str, Any]], None], name: str) -> Path:
    document = torch.load(path, weights_only=True)
    change(document)
    out = path.with_name(name)
    torch.save(document, out)
    return out


def _set_env_id(env_id: Any) -> Callable[[dict[str, Any]], None]:
    def change(document: dict[str, Any]) -> None:
        document["env_id"] = env_id

    return change


def _one_line_refusal(load: Callable[[], Any]) -> str:
    with pytest.raises(CheckpointError) as info:
        load()
    message = str(info.value)
    assert "\n" not in message
    return message


# -- a checkpoint never chooses code to run --------------------------------------------------------


@pytest.mark.parametrize(
    "env_id",
    [
        f"{MARKER_MODULE}:CartPole-v1",
        "this:CartPole-v1",
        "gymnasium.envs.classic_control:CartPole-v1",  # even a module that exists and is harmless
        f" {MARKER_MODULE}:CartPole-v1",
    ],
)
def test_a_module_qualified_env_id_is_refused_before_anything_is_imported(
    tmp_path: Path, tiny_dqn: DQNConfig, monkeypatch: pytest.MonkeyPatch, env_id: str
) -> None:
    """gymnasium.make("module:Id") imports ``module``; from a file that would let the file choose
    code to run. load and ``rlverify evaluate`` refuse it in one line, and nothing is imported."""
    marker = _marker_module(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "this", raising=False)
    source = _rewrite(_mid_episode_dqn(tmp_path, tiny_dqn), _set_env_id(env_id), CHECKPOINT)
    message = _one_line_refusal(lambda: DQN.load(source))
    assert "module" in message
    assert repr(env_id) in message
    _one_line_refusal(lambda: load_agent(source.parent))
    assert not marker.exists()
    assert MARKER_MODULE not in sys.modules
    assert "this" not in sys.modules


def test_an_env_the_caller_passes_is_used_whatever_the_file_names(
    tmp_path: Path, tiny_dqn: DQNConfig
) -> None:
    """The refusal is of the file choosing code: an env object from the caller still loads it."""
    source = _rewrite(
        _mid_episode_dqn(tmp_path, tiny_dqn), _set_env_id("this:CartPole-v1"), "hostile.pt"
    )
    agent = DQN.load(source, env=gym.make("CartPole-v1"))
    assert agent.num_timesteps == 237
    agent.learn(300)


@pytest.mark.slow
def test_rlverify_evaluate_and_resume_refuse_a_module_beside_the_run(
    tmp_path: Path, tiny_dqn: DQNConfig
) -> None:
    """The attack as the issue found it: a module beside the run and ``python -m rlverify`` run
    from that folder (whose first sys.path entry it is). Both commands refuse in one line."""
    marker = _marker_module(tmp_path)
    _rewrite(
        _mid_episode_dqn(tmp_path, tiny_dqn),
        _set_env_id(f"{MARKER_MODULE}:CartPole-v1"),
        CHECKPOINT,
    )
    for argv in (
        ["evaluate", "run", "--episodes", "1"],
        ["train", "dqn", "CartPole-v1", "--seed", "1", "--out", "run", "--resume"],
    ):
        result = subprocess.run(
            [sys.executable, "-m", "rlverify", *argv],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "PYTHONWARNINGS": "always"},
        )
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1, result.stderr
        assert not marker.exists(), argv


# -- every field is checked -------------------------------------------------------------------------


def _at(document: dict[str, Any], path: tuple[Any, ...]) -> tuple[Any, Any]:
    parent = document
    for key in path[:-1]:
        parent = parent[key]
    return parent, path[-1]


def _put(path: tuple[Any, ...], value: Any) -> Callable[[dict[str, Any]], None]:
    def change(document: dict[str, Any]) -> None:
        parent, key = _at(document, path)
        parent[key] = value() if callable(value) else value

    return change


def _drop(path: tuple[Any, ...]) -> Callable[[dict[str, Any]], None]:
    def change(document: dict[str, Any]) -> None:
        parent, key = _at(document, path)
        del parent[key]

    return change


def _scale(path: tuple[Any, ...], value: float) -> Callable[[dict[str, Any]], None]:
    def change(document: dict[str, Any]) -> None:
        parent, key = _at(document, path)
        tensor = parent[key]
        tensor = tensor.clone()
        tensor.view(-1)[0] = value
        parent[key] = tensor

    return change


def _numpy(path: tuple[Any, ...], edit: Callable[[np.ndarray], Any]) -> Callable[..., None]:
    """Edit a NumPy array as the checkpoint stores it (a tagged tensor)."""

    def change(document: dict[str, Any]) -> None:
        parent, key = _at(document, path)
        array = parent[key]["__numpy__"].numpy().copy()
        parent[key] = {"__numpy__": torch.from_numpy(np.ascontiguousarray(edit(array)))}

    return change


def _with(array: np.ndarray, index: Any, value: Any) -> np.ndarray:
    array[index] = value
    return array


DQN_CASES: dict[str, Callable[[dict[str, Any]], None]] = {
    "config-is-a-list": _put(("config",), []),
    "config-is-a-string": _put(("config",), "CartPole"),
    "config-has-a-number-key": _put(("config", 3), 1),
    "config-gamma-is-text": _put(("config", "gamma"), "0.9"),
    "config-hidden-nested": _put(("config", "hidden_sizes"), [[16]]),
    "env-id-number": _put(("env_id",), 7),
    "env-id-empty": _put(("env_id",), ""),
    "env-id-list": _put(("env_id",), ["CartPole-v1"]),
    "seed-negative": _put(("seed",), -1),
    "seed-text": _put(("seed",), "1"),
    "seed-huge": _put(("seed",), 2**70),
    "seed-bool": _put(("seed",), True),
    "version-number": _put(("rlverify_version",), 3),
    "counters-list": _put(("counters",), []),
    "timesteps-negative": _put(("counters", "num_timesteps"), -5),
    "timesteps-float": _put(("counters", "num_timesteps"), 237.5),
    "timesteps-text": _put(("counters", "num_timesteps"), "237"),
    "timesteps-wrong": _put(("counters", "num_timesteps"), 236),
    "episodes-wrong": _put(("counters", "num_episodes"), 99),
    "updates-negative": _put(("counters", "num_updates"), -1),
    "schedule-zero": _put(("counters", "schedule_total"), 0),
    "seconds-nan": _put(("counters", "train_seconds"), math.nan),
    "seconds-text": _put(("counters", "train_seconds"), "1.0"),
    "cpu-seconds-negative": _put(("counters", "train_cpu_seconds"), -1.0),
    "counters-missing-key": _drop(("counters", "num_updates")),
    "counters-extra-key": _put(("counters", "bonus"), 1),
    "last-losses-number": _put(("last_losses",), 3.0),
    "last-losses-text": _put(("last_losses",), ["a"]),
    "last-losses-length": _put(("last_losses",), [1.0, 2.0]),
    "modules-list": _put(("modules",), []),
    "module-missing": _drop(("modules", "target_network")),
    "module-extra": _put(("modules", "critic"), {}),
    "module-empty": _put(("modules", "q_network"), {}),
    "weight-nan": _scale(("modules", "q_network", "net.layers.0.weight"), math.nan),
    "weight-inf": _scale(("modules", "target_network", "net.layers.1.bias"), math.inf),
    "weight-float64": _put(
        ("modules", "q_network", "net.layers.0.weight"), lambda: torch.zeros(16, 4).double()
    ),
    "weight-shape": _put(("modules", "q_network", "net.layers.0.weight"), torch.zeros(4, 16)),
    "weight-a-list": _put(("modules", "q_network", "net.layers.0.weight"), [[0.0] * 4] * 16),
    "weight-extra": _put(("modules", "q_network", "net.layers.9.weight"), torch.zeros(1)),
    "optimizer-list": _put(("modules", "optimizer"), []),
    "adam-moment-shape": _put(("modules", "optimizer", "state", 0, "exp_avg"), torch.zeros(3)),
    "adam-moment-nan": _scale(("modules", "optimizer", "state", 1, "exp_avg_sq"), math.nan),
    "adam-moment-negative": _scale(("modules", "optimizer", "state", 1, "exp_avg_sq"), -1.0),
    "adam-step-shape": _put(("modules", "optimizer", "state", 0, "step"), torch.zeros(2)),
    "adam-state-extra-index": _put(("modules", "optimizer", "state", 17), {}),
    "adam-state-extra-key": _put(
        ("modules", "optimizer", "state", 0, "max_exp_avg_sq"), torch.zeros(16, 4)
    ),
    "adam-lr-nan": _put(("modules", "optimizer", "param_groups", 0, "lr"), math.nan),
    "adam-lr-text": _put(("modules", "optimizer", "param_groups", 0, "lr"), "0.001"),
    "adam-betas": _put(("modules", "optimizer", "param_groups", 0, "betas"), [2.0, 0.999]),
    "adam-amsgrad": _put(("modules", "optimizer", "param_groups", 0, "amsgrad"), True),
    "adam-not-fused": _put(("modules", "optimizer", "param_groups", 0, "fused"), False),
    "adam-params": _put(("modules", "optimizer", "param_groups", 0, "params"), [0, 0, 1, 2]),
    "adam-two-groups": _put(("modules", "optimizer", "param_groups"), lambda: []),
    "buffer-list": _put(("buffer",), []),
    "buffer-actions-list": _put(("buffer", "actions"), [0, 1]),
    "buffer-action-out-of-range": _numpy(("buffer", "actions"), lambda a: _with(a, 5, 7)),
    "buffer-action-negative": _numpy(("buffer", "actions"), lambda a: _with(a, 0, -1)),
    "buffer-actions-float": _numpy(("buffer", "actions"), lambda a: a.astype(np.float32)),
    "buffer-observation-nan": _numpy(("buffer", "observations"), lambda a: _with(a, 3, np.nan)),
    "buffer-reward-inf": _numpy(("buffer", "rewards"), lambda a: _with(a, 3, np.inf)),
    "buffer-terminated-int": _numpy(("buffer", "terminated"), lambda a: a.astype(np.int64)),
    "buffer-size-huge": _put(("buffer", "size"), 10**6),
    "buffer-size-text": _put(("buffer", "size"), "237"),
    "buffer-position": _put(("buffer", "position"), 5),
    "buffer-missing-field": _drop(("buffer", "rewards")),
    "buffer-extra-field": _put(("buffer", "priorities"), []),
    "rng-list": _put(("rng",), []),
    "rng-numpy-list": _put(("rng", "numpy"), []),
    "rng-numpy-other-generator": _put(
        ("rng", "numpy"), lambda: np.random.MT19937(0).state | {"bit_generator": "MT19937"}
    ),
    "rng-numpy-state-text": _put(("rng", "numpy", "state", "state"), "7"),
    "rng-torch-short": _put(("rng", "torch"), torch.zeros(10, dtype=torch.uint8)),
    "rng-torch-list": _put(("rng", "torch"), [0] * 5056),
    "rng-env-text": _put(("rng", "env"), "x"),
    "rng-action-space-missing": _drop(("rng", "action_space")),
    "episode-list": _put(("episode",), []),
    "episode-actions-list": _put(("episode", "actions"), [0, 1]),
    "episode-action-out-of-range": _numpy(("episode", "actions"), lambda a: _with(a, 0, 5)),
    "episode-actions-float": _numpy(("episode", "actions"), lambda a: a.astype(np.float64)),
    "episode-actions-2d": _numpy(("episode", "actions"), lambda a: a.reshape(-1, 1)),
    "episode-too-long": _numpy(("episode", "actions"), lambda a: np.zeros(10**5, np.int64)),
    "episode-length-text": _put(("episode", "length"), "5"),
    "episode-length-wrong": _put(("episode", "length"), 1),
    "episode-observation-shape": _numpy(("episode", "observation"), lambda a: a[:2]),
    "episode-observation-list": _put(("episode", "observation"), [0.0, 0.0, 0.0, 0.0]),
    "episode-reset-seed-text": _put(("episode", "reset_seed"), "1"),
    "episode-return-text": _put(("episode", "return"), "3"),
    "episode-return-inf": _put(("episode", "return"), math.inf),
    "episode-loss-sums-length": _put(("episode", "loss_sums"), []),
    "episode-loss-count-negative": _put(("episode", "loss_count"), -1),
    "episode-env-rng-text": _put(("episode", "env_rng_before_reset"), "x"),
    "episode-extra-key": _put(("episode", "extra"), 1),
    "log-list": _put(("log",), []),
    "log-column-text": _put(("log", "return"), "x"),
    "log-column-short": _put(("log", "return"), []),
    "log-value-text": lambda document: document["log"].update(
        length=[str(v) for v in document["log"]["length"]]
    ),
    "log-missing-column": _drop(("log", "exploration")),
    "log-extra-column": _put(("log", "score"), []),
    "top-missing-key": _drop(("buffer",)),
    "top-extra-key": _put(("hooks",), "x"),
}


@pytest.fixture(scope="module")
def dqn_source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = DQNConfig(
        total_timesteps=600,
        learning_starts=100,
        batch_size=16,
        buffer_size=2_000,
        hidden_sizes=(16,),
        target_update_interval=50,
        train_freq=2,
    )
    torch.set_num_threads(1)
    return _mid_episode_dqn(tmp_path_factory.mktemp("dqn"), config)


def test_the_unchanged_checkpoint_loads(dqn_source: Path) -> None:
    """The cases below edit this file; untouched, it loads (so each refusal is the edit's)."""
    assert DQN.load(dqn_source).num_timesteps == 237
    document = torch.load(dqn_source, weights_only=True)
    assert document["log"]["return"], "the run must have finished an episode for the log cases"
    assert document["episode"]["actions"]["__numpy__"].numel() > 1


@pytest.mark.parametrize("case", sorted(DQN_CASES))
def test_a_malformed_dqn_field_is_one_line(dqn_source: Path, case: str) -> None:
    """Each edit (wrong type, out of range, missing or unexpected key, non-finite weight) is a
    one-line CheckpointError, on load and on ``rlverify evaluate``'s path."""
    source = _rewrite(dqn_source, DQN_CASES[case], f"{case}.pt")
    _one_line_refusal(lambda: DQN.load(source))
    _one_line_refusal(lambda: load_agent(source))


DDPG_CASES: dict[str, Callable[[dict[str, Any]], None]] = {
    "buffer-action-beyond-one": _numpy(("buffer", "actions"), lambda a: _with(a, (2, 0), 1.5)),
    "buffer-action-nan": _numpy(("buffer", "actions"), lambda a: _with(a, (2, 0), np.nan)),
    "buffer-actions-flat": _numpy(("buffer", "actions"), lambda a: a.reshape(-1)),
    "noise-state-shape": _numpy(("modules", "noise", "state"), lambda a: np.zeros(3)),
    "noise-state-nan": _numpy(("modules", "noise", "state"), lambda a: _with(a, 0, np.nan)),
    "noise-is-a-list": _put(("modules", "noise"), []),
    "noise-extra-key": _put(("modules", "noise", "theta"), 0.3),
    "episode-action-beyond-bounds": _numpy(("episode", "actions"), lambda a: _with(a, 0, 9.0)),
    "episode-action-nan": _numpy(("episode", "actions"), lambda a: _with(a, 0, np.nan)),
    "episode-actions-flat": _numpy(("episode", "actions"), lambda a: a.reshape(-1)),
    "critic-weight-nan": _scale(("modules", "critic_target", "net.layers.0.weight"), math.nan),
    "critic-adam-nan": _scale(("modules", "critic_optimizer", "state", 0, "exp_avg"), math.inf),
    "last-losses-one": _put(("last_losses",), [1.0]),
}


def test_the_unchanged_ddpg_checkpoint_loads(tmp_path: Path, tiny_ddpg: DDPGConfig) -> None:
    assert DDPG.load(_mid_episode_ddpg(tmp_path, tiny_ddpg)).num_timesteps == 163


@pytest.mark.parametrize("case", sorted(DDPG_CASES))
def test_a_malformed_ddpg_field_is_one_line(
    tmp_path: Path, tiny_ddpg: DDPGConfig, case: str
) -> None:
    source = _rewrite(_mid_episode_ddpg(tmp_path, tiny_ddpg), DDPG_CASES[case], f"{case}.pt")
    _one_line_refusal(lambda: DDPG.load(source))


def _paths(value: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path of a nested checkpoint document, leaves and inner nodes alike."""
    if isinstance(value, dict):
        found = [prefix] if prefix else []
        for key, item in value.items():
            found += _paths(item, (*prefix, key))
        return found
    if isinstance(value, list) and value and isinstance(value[0], dict):
        found = [prefix]
        for index, item in enumerate(value):
            found += _paths(item, (*prefix, index))
        return found
    return [prefix]


_WRONG: list[Any] = [None, [], "x", -1, math.nan, 2**70, True]


@pytest.mark.slow
def test_every_field_replaced_by_a_wrong_value_is_refused_or_harmless(dqn_source: Path) -> None:
    """The class, not only the instances above: every field of the document, each replaced by
    values of other kinds. Loading either refuses in one line or gives an agent that still
    trains (or stops with a one-line error); no other exception escapes. (The fields inside a
    generator's state are NumPy's to check: the state as a whole is replaced instead.)"""
    decoded = ckpt.decode(torch.load(dqn_source, weights_only=True))
    paths = [
        path
        for path in _paths(decoded)
        if path[0] not in ("format", "format_version")
        and not (path[0] == "rng" and len(path) > 2)
        and path[:2] != ("episode", "env_rng_before_reset")
    ]
    assert len(paths) > 80
    for path in paths:
        for wrong in _WRONG:
            edited = copy.deepcopy(decoded)
            parent, key = _at(edited, path)
            parent[key] = wrong
            try:
                agent = DQN.restore(edited, None, "fuzz.pt")
            except CheckpointError as error:
                if "\n" in str(error):
                    raise AssertionError(f"{path} = {wrong!r}: two lines: {error}") from None
                continue
            except Exception as error:  # pragma: no cover - what the test exists to catch
                raise AssertionError(
                    f"{path} = {wrong!r}: {type(error).__name__}: {error}"
                ) from None
            if path[0] == "config":
                continue  # a valid config, if an odd one (gradient_steps=2**70 is valid, and slow)
            try:
                agent.learn(agent.num_timesteps + 3)
            except RlverifyError:  # a config that loads but diverges (learning_rate=2**70)
                continue
            except Exception as error:  # pragma: no cover
                raise AssertionError(
                    f"{path} = {wrong!r}: {type(error).__name__}: {error}"
                ) from None


# -- what torch.load itself says stays below the refusal --------------------------------------------


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_a_plain_pickle_gives_the_refusal_and_no_warning(tmp_path: Path, protocol: int) -> None:
    """torch warns about pickle protocols it did not write; that warning is not ours to show
    above a refusal (the command line would print it as two extra lines)."""
    path = tmp_path / "plain.pt"
    path.write_bytes(pickle.dumps({"format": "rlverify-agent-checkpoint"}, protocol=protocol))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _one_line_refusal(lambda: DQN.load(path))
    assert [str(w.message) for w in caught] == []


def test_evaluate_refuses_non_finite_weights_in_one_line(
    tmp_path: Path, tiny_dqn: DQNConfig, capsys: pytest.CaptureFixture[str]
) -> None:
    """A NaN weight would evaluate silently to a meaningless score; it is refused instead."""
    source = _rewrite(
        _mid_episode_dqn(tmp_path, tiny_dqn),
        _scale(("modules", "q_network", "net.layers.1.weight"), math.nan),
        CHECKPOINT,
    )
    code = main(["evaluate", str(source.parent), "--episodes", "1"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert "not finite" in err
