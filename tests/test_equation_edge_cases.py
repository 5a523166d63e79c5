"""Edge cases of the target updates and of epsilon_greedy where the two backends used to disagree
or fail without naming the argument: aliased target updates, a generator on another device.

The other equations' edge cases (losses beyond float64's range, tensors on different devices,
indices on an accelerator) live in their own test files, tests/equations/test_<name>.py."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from rlverify import reference

torch = pytest.importorskip("torch")

import rlverify.torch as rlt  # noqa: E402

pytestmark = pytest.mark.needs_torch

UPDATES = ["soft_update", "hard_update"]


def _update(backend: str, name: str, target: Sequence[Any], online: Sequence[Any]) -> Any:
    module = rlt if backend == "torch" else reference
    kwargs = {"tau": 0.5} if name == "soft_update" else {}
    return getattr(module, name)(target, online, **kwargs)


def _arrays(backend: str, *values: list[float]) -> list[Any]:
    if backend == "torch":
        return [torch.tensor(v, dtype=torch.float64) for v in values]
    return [np.array(v, dtype=np.float64) for v in values]


# -- target updates that would write one tensor twice, or read what they write ---------------------


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_the_same_tensor_twice_in_the_target_is_refused(name: str, backend: str) -> None:
    """[a, a] as the target: torch would update ``a`` twice (τ applied twice, silently); the
    reference would return two different arrays for one tensor. Both refuse, naming both places."""
    (a,) = _arrays(backend, [0.0, 0.0])
    online = _arrays(backend, [1.0, 1.0], [3.0, 3.0])
    with pytest.raises(
        ValueError, match=r"^target\[0\] and target\[1\] are the same (tensor|array)"
    ):
        _update(backend, name, [a, a], online)
    if backend == "torch":
        assert torch.equal(a, torch.zeros(2, dtype=torch.float64))  # nothing written


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_overlapping_target_views_are_refused(name: str, backend: str) -> None:
    """Two target views that overlap would be written twice where they meet."""
    (buffer,) = _arrays(backend, [0.0, 0.0, 0.0])
    online = _arrays(backend, [1.0, 1.0], [3.0, 3.0])
    with pytest.raises(ValueError, match=r"^target\[0\] and target\[1\] share memory"):
        _update(backend, name, [buffer[:2], buffer[1:]], online)


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_a_target_sharing_memory_with_an_online_tensor_is_refused(name: str, backend: str) -> None:
    """A target that overlaps an online tensor: the update would read what it writes."""
    (buffer,) = _arrays(backend, [0.0, 1.0, 2.0, 3.0])
    (other,) = _arrays(backend, [5.0, 5.0])
    with pytest.raises(ValueError, match=r"^target\[1\] shares memory with online\[0\]"):
        _update(backend, name, [other, buffer[1:3]], [buffer[0:2], buffer[2:4]])
    (a, b) = _arrays(backend, [0.0], [1.0])
    with pytest.raises(ValueError, match=r"^target\[[01]\] is online\[[01]\]"):
        _update(backend, name, [a, b], [b, a])


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_an_overlap_is_named_by_its_positions_whatever_the_memory_order(
    name: str, backend: str
) -> None:
    """The refusal names the two positions and what they are (two targets, or a target and an
    online tensor) also when the later target lies first in memory, and when the online tensor
    is not the first one."""
    (buffer,) = _arrays(backend, [0.0, 0.0, 0.0])
    online = _arrays(backend, [1.0, 1.0], [3.0, 3.0])
    with pytest.raises(ValueError, match=r"^target\[[01]\] and target\[[01]\] share memory"):
        _update(backend, name, [buffer[1:], buffer[:2]], online)
    (buffer,) = _arrays(backend, [0.0, 1.0, 2.0, 3.0])
    (other, first) = _arrays(backend, [5.0, 5.0], [7.0, 7.0])
    with pytest.raises(ValueError, match=r"^target\[1\] shares memory with online\[1\]:"):
        _update(backend, name, [other, buffer[1:3]], [first, buffer[0:2]])


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_a_strided_target_is_refused_where_it_overlaps_another(name: str, backend: str) -> None:
    """A non-contiguous target (a transposed matrix) reaches as far as its last element: a target
    view of that element overlaps it and is refused."""
    (flat,) = _arrays(backend, [0.0] * 6)
    matrix = flat.reshape(2, 3)
    (online_matrix, online_element) = _arrays(backend, [1.0] * 6, [5.0])
    online = [online_matrix.reshape(3, 2), online_element]
    with pytest.raises(ValueError, match=r"^target\[[01]\] and target\[[01]\] share memory"):
        _update(backend, name, [matrix.T, matrix[1, 2:3]], online)


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_a_strided_target_ending_where_another_begins_is_no_overlap(
    name: str, backend: str
) -> None:
    """A transposed matrix reaches exactly to its last element and no further: a target view
    that begins right after it is accepted."""
    (flat,) = _arrays(backend, [0.0] * 8)
    (online_matrix, online_rest) = _arrays(backend, [2.0] * 6, [2.0, 2.0])
    target = [flat[:6].reshape(2, 3).T, flat[6:]]
    result = _update(backend, name, target, [online_matrix.reshape(3, 2), online_rest])
    expected = 1.0 if name == "soft_update" else 2.0
    got = flat.tolist() if backend == "torch" else [*result[0].ravel(), *result[1]]
    assert got == [expected] * 8


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_a_target_lying_first_in_memory_or_inside_a_wide_online_tensor_is_refused(
    name: str, backend: str
) -> None:
    """A target that overlaps an online tensor is refused also when it is the only pair and the
    target begins first, and when it lies inside a wide online tensor past a narrower one."""
    (buffer,) = _arrays(backend, [0.0, 1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"^target\[0\] shares memory with online\[0\]:"):
        _update(backend, name, [buffer[0:2]], [buffer[1:3]])
    (elsewhere,) = _arrays(backend, [5.0, 5.0, 5.0, 5.0])
    with pytest.raises(ValueError, match=r"^target\[1\] shares memory with online\[0\]:"):
        _update(backend, name, [elsewhere, buffer[2:3]], [buffer[0:4], buffer[1:2]])


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_an_empty_view_inside_another_target_is_no_overlap(name: str, backend: str) -> None:
    """An empty view holds no element, so it overlaps nothing, even where its address lies inside
    another target: the update goes ahead."""
    (flat,) = _arrays(backend, [0.0, 0.0, 0.0])
    online = _arrays(backend, [2.0, 2.0, 2.0], [])
    result = _update(backend, name, [flat, flat[1:1]], online)
    expected = 1.0 if name == "soft_update" else 2.0
    got = flat if backend == "torch" else result[0]
    assert got.tolist() == [expected] * 3
    # an empty target does not end the search: the same tensor twice after it is still refused
    (empty, a) = _arrays(backend, [], [0.0])
    with pytest.raises(ValueError, match=r"^target\[1\] and target\[2\] are the same"):
        _update(backend, name, [empty, a, a], _arrays(backend, [], [1.0], [1.0]))


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_the_same_one_byte_buffer_twice_in_the_target_is_refused(name: str, backend: str) -> None:
    """Even a tensor of one byte (a one-element uint8 buffer) is one tensor: twice in the target
    it is refused, naming both places."""
    if backend == "torch":
        flag, online = torch.zeros(1, dtype=torch.uint8), [torch.ones(1, dtype=torch.uint8)] * 2
    else:
        flag, online = np.zeros(1, dtype=np.uint8), [np.ones(1, dtype=np.uint8)] * 2
    with pytest.raises(ValueError, match=r"^target\[0\] and target\[1\] are the same"):
        _update(backend, name, [flag, flag], online)


@pytest.mark.parametrize("name", UPDATES)
def test_tensors_without_memory_are_never_taken_for_overlapping(name: str) -> None:
    """Meta tensors have no memory (a data pointer of 0): several of them are a valid target."""
    target = [torch.zeros(2, device="meta"), torch.zeros(3, device="meta")]
    online = [torch.ones(2, device="meta"), torch.ones(3, device="meta")]
    _update("torch", name, target, online)


@pytest.mark.parametrize("name", UPDATES)
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_disjoint_views_of_one_buffer_are_updated(name: str, backend: str) -> None:
    """A flat parameter buffer cut into views that do not overlap is a valid target, and online
    tensors may share memory with each other."""
    (flat,) = _arrays(backend, [0.0, 0.0, 0.0, 0.0])
    (online,) = _arrays(backend, [2.0, 2.0])
    result = _update(backend, name, [flat[:2], flat[2:]], [online, online])
    expected = 1.0 if name == "soft_update" else 2.0
    if backend == "torch":
        assert torch.equal(flat, torch.full((4,), expected, dtype=torch.float64))
    else:
        for array in result:
            np.testing.assert_array_equal(array, [expected, expected])


# -- tensors on different devices ------------------------------------------------------------------


def _meta(shape: tuple[int, ...], dtype: Any = None) -> Any:
    return torch.zeros(shape, dtype=dtype or torch.float32, device="meta")


B, A = 3, 2


def test_epsilon_greedy_names_a_generator_on_another_device() -> None:
    """rng must be on the device of q_values; torch's own error names neither."""
    with pytest.raises(ValueError, match=r"^rng is on cpu but q_values on meta$"):
        rlt.epsilon_greedy(_meta((B, A)), epsilon=0.5, rng=torch.Generator())


# -- tensors checked once (rlverify.torch.target_update.check_pairs) -------------------------------


def _network_tensors(seed: int) -> list[Any]:
    """A small network's kinds of tensors: float32 matrices and vectors, and an integer buffer."""
    generator = torch.Generator().manual_seed(seed)
    return [
        torch.randn(5, 3, generator=generator),
        torch.randn(5, generator=generator),
        torch.tensor(seed, dtype=torch.int64),
    ]


@pytest.mark.parametrize("name", UPDATES)
def test_checked_pairs_update_bit_for_bit_as_plain_lists(name: str) -> None:
    """Tensors checked once by ``check_pairs`` and passed back get the very update the plain lists
    get, call after call; only the target changes."""
    from rlverify.torch.target_update import check_pairs

    plain_target, plain_online = _network_tensors(1), _network_tensors(2)
    target, online = _network_tensors(1), _network_tensors(2)
    checked_target, checked_online = check_pairs(target, online)
    assert list(checked_target) == target and list(checked_online) == online
    for step in range(3):
        _update("torch", name, plain_target, plain_online)
        _update("torch", name, checked_target, checked_online)
        for got, expected in zip([*target, *online], [*plain_target, *plain_online], strict=True):
            assert torch.equal(got, expected), step
        for tensor in [*plain_online, *online]:
            tensor.add_(1)


@pytest.mark.parametrize(
    ("target", "online", "error", "message"),
    [
        ([torch.zeros(2)], [torch.zeros(3)], ValueError, r"^tensor 0: target \(2,\)"),
        ([torch.zeros(2)], [torch.zeros(2), torch.zeros(2)], ValueError, "^target has 1 tensors"),
        ([torch.zeros(2)], [torch.zeros(2, dtype=torch.float64)], ValueError, "does not match"),
        ([torch.zeros(2)], [[0.0, 0.0]], TypeError, r"^online\[0\] must be a torch.Tensor"),
        (torch.zeros(2), [torch.zeros(2)], TypeError, "^target must be a torch.nn.Module"),
    ],
)
def test_check_pairs_refuses_what_the_updates_refuse(
    target: Any, online: Any, error: type[Exception], message: str
) -> None:
    """``check_pairs`` refuses, with the same error, what each update refuses."""
    from rlverify.torch.target_update import check_pairs

    for name in UPDATES:
        with pytest.raises(error, match=message):
            _update("torch", name, target, online)
    with pytest.raises(error, match=message):
        check_pairs(target, online)


@pytest.mark.parametrize("name", UPDATES)
def test_the_updates_check_again_what_check_pairs_returned(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``check_pairs`` returns plain tuples and the updates check them again on every call, so
    sides of two calls, the two swapped, or one side with a plain list are refused as any lists
    are (here: those pairs would update each tensor with itself)."""
    from rlverify.torch import target_update
    from rlverify.torch.target_update import check_pairs

    a, b = _network_tensors(1), _network_tensors(2)
    a_target, b_online = check_pairs(a, b)
    b_target, a_online = check_pairs(b, a)
    assert type(a_target) is tuple and list(a_target) == a
    pairs = [(a_target, a_online), (b_target, b_online), (a_target, a), (a, a_online)]
    for target, online in pairs:  # each a tensor list with itself
        with pytest.raises(ValueError, match=r"^tensor 0 is the same tensor in target and online"):
            _update("torch", name, target, online)

    checked: list[object] = []
    real = target_update.check_pairs

    def counting(target: Any, online: Any) -> Any:
        checked.append(target)
        return real(target, online)

    monkeypatch.setattr(target_update, "check_pairs", counting)
    _update("torch", name, a_target, b_online)
    assert checked == [a_target]  # checked again
