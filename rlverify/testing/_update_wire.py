"""Step cases and runs of an update step as plain data, for ``rlverify check --update``.

The parent sends the child one :class:`~rlverify.registry.steps.cases.StepCase` per example
(:func:`case_document`, read back by :func:`case_from`) with the batch layout
(:func:`conventions_document`); the child runs the step on it and sends back the
:class:`~rlverify.testing.update.runner.Run` (:func:`run_document`). The parent reads that reply
with :func:`run_from`, which accepts only what a run of this step on this case can be: the calls
the case has, every snapshot with the networks, shapes and dtype the case's networks have, the
first call starting from the case's own networks and every other call from where the one before it
ended, gradients where the optimiser owns parameters, names the step's record knows. Anything else
is a :class:`~rlverify.testing._wire.ProtocolError`, which the check reports as a failure.

Arrays travel as :func:`~rlverify.testing._wire.write_array` documents; nothing is unpickled.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlverify.registry.cases import MLPParams
from rlverify.registry.steps.cases import Arrays, BatchArrays, StepCase
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.trajectory import CallRecord, StepEvent, Trajectory
from rlverify.testing._replies import raised_exception
from rlverify.testing._wire import ProtocolError, read_array, write_array
from rlverify.testing.conventions import Conventions
from rlverify.testing.update.runner import _BATCH_FIELDS, FOREIGN, Run

__all__ = [
    "case_document",
    "case_from",
    "conventions_document",
    "conventions_from",
    "run_document",
    "run_from",
]

_MAX_EVENTS = 64
"""The most optimiser steps one call may report (a step takes a handful)."""

_MAX_TEXT = 2000


# --- parent to child: the case and the layout ----------------------------------------------------


def _network_document(params: MLPParams) -> dict[str, Any]:
    return {
        "weights": [write_array(w) for w in params.weights],
        "biases": [write_array(b) for b in params.biases],
        "hidden_activation": params.hidden_activation,
        "output_activation": params.output_activation,
        "state_features": params.state_features,
        "log_std_bounds": None if params.log_std_bounds is None else list(params.log_std_bounds),
    }


def _network_from(document: dict[str, Any]) -> MLPParams:
    bounds = document["log_std_bounds"]
    return MLPParams(
        weights=tuple(read_array(w) for w in document["weights"]),
        biases=tuple(read_array(b) for b in document["biases"]),
        hidden_activation=document["hidden_activation"],
        output_activation=document["output_activation"],
        state_features=document["state_features"],
        log_std_bounds=None if bounds is None else (float(bounds[0]), float(bounds[1])),
    )


def _arrays_or_none(arrays: tuple[NDArray[np.float64], ...] | None) -> list[Any] | None:
    return None if arrays is None else [write_array(a) for a in arrays]


def _tuple_or_none(documents: list[Any] | None) -> tuple[NDArray[Any], ...] | None:
    return None if documents is None else tuple(read_array(d) for d in documents)


def case_document(case: StepCase) -> dict[str, Any]:
    """``case`` as plain data."""
    return {
        "algorithm": case.algorithm,
        "batches": [
            {name: write_array(getattr(batch, name)) for name in _BATCH_FIELDS}
            for batch in case.batches
        ],
        "networks": {name: _network_document(p) for name, p in case.networks.items()},
        "gamma": case.gamma,
        "tau": case.tau,
        "noises": _arrays_or_none(case.noises),
        "noise_clip": case.noise_clip,
        "policy_delay": case.policy_delay,
        "form": case.form,
        "next_noises": _arrays_or_none(case.next_noises),
        "temperature_noises": _arrays_or_none(case.temperature_noises),
        "scalars": dict(case.scalars),
        "alpha": case.alpha,
        "target_entropy": case.target_entropy,
    }


def case_from(document: dict[str, Any]) -> StepCase:
    """The case :func:`case_document` wrote (read by the child, from the parent)."""
    return StepCase(
        algorithm=document["algorithm"],
        batches=tuple(
            BatchArrays(**{name: read_array(batch[name]) for name in _BATCH_FIELDS})
            for batch in document["batches"]
        ),
        networks={name: _network_from(p) for name, p in document["networks"].items()},
        gamma=document["gamma"],
        tau=document["tau"],
        noises=_tuple_or_none(document["noises"]),
        noise_clip=document["noise_clip"],
        policy_delay=document["policy_delay"],
        form=document["form"],
        next_noises=_tuple_or_none(document["next_noises"]),
        temperature_noises=_tuple_or_none(document["temperature_noises"]),
        scalars=dict(document["scalars"]),
        alpha=document["alpha"],
        target_entropy=document["target_entropy"],
    )


def conventions_document(conventions: Conventions) -> dict[str, Any]:
    return dataclasses.asdict(conventions)


def conventions_from(document: dict[str, Any]) -> Conventions:
    return Conventions(**document)


# --- child to parent: the run --------------------------------------------------------------------


def _snapshot_document(snapshot: Mapping[str, Arrays]) -> dict[str, Any]:
    return {name: [write_array(a) for a in arrays] for name, arrays in snapshot.items()}


def run_document(run: Run) -> dict[str, Any]:
    """``run`` as plain data (written by the child)."""
    return {
        "calls": [
            {
                "start": _snapshot_document(call.start),
                "events": [
                    {
                        "optimizer": event.optimizer,
                        "gradient": [write_array(g) for g in event.gradient],
                        "missing": list(event.missing),
                        "before": _snapshot_document(event.before),
                        "after": None if event.after is None else _snapshot_document(event.after),
                    }
                    for event in call.events
                ],
                "end": _snapshot_document(call.end),
                "leftover": _snapshot_document(call.leftover),
                "target_grads": list(call.target_grads),
            }
            for call in run.trajectory.calls
        ],
        "crash": None if run.crash is None else [type(run.crash).__name__, str(run.crash)],
        "crash_call": run.crash_call,
        "warned": run.warned[:_MAX_EVENTS],
        "modified_batch": [list(entry) for entry in run.modified_batch],
        "settings_changed": [list(entry) for entry in run.settings_changed],
        "altered_steps": [list(entry) for entry in run.altered_steps],
    }


def _require(condition: bool, why: str) -> None:
    if not condition:
        raise ProtocolError(why)


def _object(document: Any, keys: set[str], what: str) -> dict[str, Any]:
    _require(isinstance(document, dict) and set(document) == keys, f"{what} is not a record")
    result: dict[str, Any] = document
    return result


def _triples(document: Any, limit: int, records: str, record: str) -> list[list[Any]]:
    """The first ``limit`` entries of a list of three-item records, each checked to be one
    (``records``, ``record``: what the list and one entry are, for the message)."""
    _require(isinstance(document, list), f"{records} are not a list")
    entries: list[list[Any]] = document[:limit]
    for item in entries:
        _require(isinstance(item, list) and len(item) == 3, f"{record} is not a record")
    return entries


def _index(value: Any, limit: int, what: str) -> int:
    _require(type(value) is int and 0 <= value < limit, f"{what} is not one of the calls")
    result: int = value
    return result


def _text(value: Any, what: str) -> str:
    _require(isinstance(value, str) and len(value) <= _MAX_TEXT, f"{what} is not a short text")
    result: str = value
    return result


def _arrays(document: Any, expected: Arrays, what: str) -> Arrays:
    """Arrays of exactly ``expected``'s shapes, float64."""
    _require(
        isinstance(document, list) and len(document) == len(expected),
        f"{what} has {len(document) if isinstance(document, list) else 'no'} parameters, the "
        f"network {len(expected)}",
    )
    arrays = []
    for index, (item, like) in enumerate(zip(document, expected, strict=True)):
        array = read_array(item)
        _require(
            array.dtype == np.float64 and array.shape == like.shape,
            f"parameter {index} of {what} is {array.dtype} {list(array.shape)}, the network's "
            f"float64 {list(like.shape)}",
        )
        arrays.append(array)
    return arrays


def _snapshot(document: Any, expected: Mapping[str, Arrays], what: str) -> dict[str, Arrays]:
    _require(
        isinstance(document, dict) and set(document) == set(expected),
        f"{what} does not name the case's networks",
    )
    return {name: _arrays(document[name], expected[name], f"{name} in {what}") for name in expected}


def _same(a: Mapping[str, Arrays], b: Mapping[str, Arrays]) -> bool:
    return all(np.array_equal(x, y, equal_nan=True) for name in a for x, y in zip(a[name], b[name]))


def run_from(
    document: Any,
    record: StepAlgorithm,
    case: StepCase,
    initial: Mapping[str, Arrays],
    owned: Mapping[str, Arrays],
) -> Run:
    """The run the child reports, checked against the case (see the module docstring).
    ``initial`` is every network's parameters as the kit builds them for ``case``; ``owned`` the
    parameters each of the case's optimisers owns, by optimiser."""
    top = _object(
        document,
        {
            "calls",
            "crash",
            "crash_call",
            "warned",
            "modified_batch",
            "settings_changed",
            "altered_steps",
        },
        "the run",
    )
    calls_in_case = len(case.batches)
    crash = None
    crash_call = 0
    if top["crash"] is not None:
        crashed = top["crash"]
        _require(isinstance(crashed, list) and len(crashed) == 2, "a crash is not a name and text")
        crash = raised_exception(*crashed)
        crash_call = _index(top["crash_call"], calls_in_case, "the crashed call")
    else:
        _require(top["crash_call"] == 0, "a run without a crash names a crashed call")
    calls = top["calls"]
    expected_calls = crash_call + 1 if crash is not None else calls_in_case
    _require(
        isinstance(calls, list) and len(calls) == expected_calls,
        f"the run has {len(calls) if isinstance(calls, list) else 'no'} calls, the case "
        f"{expected_calls}",
    )
    online = {
        network: initial[network] for network in record.owned(case.form) if network in initial
    }
    targets = set(record.targets.values())
    known = {*owned, FOREIGN}
    trajectory = Trajectory()
    previous: Mapping[str, Arrays] = initial
    for number, entry in enumerate(calls, start=1):
        where = f"call {number}"
        call_doc = _object(entry, {"start", "events", "end", "leftover", "target_grads"}, where)
        start = _snapshot(call_doc["start"], initial, f"the start of {where}")
        _require(
            _same(start, previous),
            f"{where} starts from networks the kit did not give it"
            if number == 1
            else f"{where} does not start where call {number - 1} ended",
        )
        events_doc = call_doc["events"]
        _require(
            isinstance(events_doc, list) and len(events_doc) <= _MAX_EVENTS,
            f"the optimiser steps of {where} are not a list",
        )
        events = []
        for event_doc in events_doc:
            event = _object(
                event_doc, {"optimizer", "gradient", "missing", "before", "after"}, "a step"
            )
            name = event["optimizer"]
            _require(name in known, f"a step in {where} names no optimiser of the case")
            missing = event["missing"]
            if name == FOREIGN:
                # Another optimiser's parameters are the step's own: the judge only counts it.
                _require(isinstance(event["gradient"], list), "a gradient is not a list")
                gradient = [read_array(g) for g in event["gradient"][:_MAX_EVENTS]]
            else:
                gradient = _arrays(event["gradient"], list(owned[name]), f"{name}'s gradient")
            _require(
                isinstance(missing, list)
                and all(type(i) is int and 0 <= i < len(gradient) for i in missing)
                and len(set(missing)) == len(missing),
                f"the missing gradients of {name} in {where} are not its parameters",
            )
            _require(
                all(not np.any(gradient[i]) for i in missing),
                f"a missing gradient of {name} in {where} is not zero",
            )
            after = event["after"]
            events.append(
                StepEvent(
                    name,
                    gradient,
                    tuple(missing),
                    _snapshot(event["before"], initial, f"the networks before {name}.step()"),
                    None
                    if after is None
                    else _snapshot(after, initial, f"the networks after {name}.step()"),
                )
            )
        end = _snapshot(call_doc["end"], initial, f"the end of {where}")
        leftover = _snapshot(call_doc["leftover"], online, f"the .grad left after {where}")
        target_grads = call_doc["target_grads"]
        _require(
            isinstance(target_grads, list) and all(t in targets for t in target_grads),
            f"{where} names a target network the case does not have",
        )
        record_ = CallRecord(start, events, end, leftover, tuple(target_grads))
        trajectory.calls.append(record_)
        previous = end
    warned = top["warned"]
    _require(isinstance(warned, list) and len(warned) <= _MAX_EVENTS, "warnings are not a list")
    limit = _MAX_EVENTS * calls_in_case
    modified_batch = []
    for at, field, during in _triples(
        top["modified_batch"], limit, "the changed batches", "a changed batch"
    ):
        _require(field in _BATCH_FIELDS, "a changed batch names no field of a batch")
        modified_batch.append(
            (
                _index(at, expected_calls, "a changed batch"),
                str(field),
                _index(during, expected_calls, "a changed batch"),
            )
        )
    settings_changed = []
    for at, optimizer, setting in _triples(
        top["settings_changed"], limit, "the changed settings", "a changed setting"
    ):
        _require(optimizer in owned, "a changed setting names no optimiser of the case")
        settings_changed.append(
            (
                _index(at, expected_calls, "a changed setting"),
                str(optimizer),
                _text(setting, "a setting"),
            )
        )
    altered_steps = []
    for at, optimizer, difference in _triples(
        top["altered_steps"], limit, "the altered optimiser steps", "an altered step"
    ):
        _require(optimizer in owned, "an altered step names no optimiser of the case")
        _require(
            type(difference) in (int, float) and difference > 0,
            "an altered step's difference is not a positive number",
        )
        altered_steps.append(
            (_index(at, expected_calls, "an altered step"), str(optimizer), float(difference))
        )
    return Run(
        trajectory,
        crash=crash,
        crash_call=crash_call,
        warned=[_text(w, "a warning") for w in warned],
        modified_batch=modified_batch,
        settings_changed=settings_changed,
        altered_steps=altered_steps,
    )
