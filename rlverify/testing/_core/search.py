"""How a kit's search runs: Hypothesis' settings, its draws independent of what the process has
imported, and torch on one thread meanwhile."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from typing import Any

from hypothesis import HealthCheck, Phase, Verbosity, settings

__all__ = ["search_settings", "single_threaded", "without_local_constants"]


def search_settings(
    max_examples: int,
    phases: Sequence[Phase],
    *,
    derandomize: bool = True,
    report_multiple_bugs: bool = True,
) -> settings:
    """A search that is the same on every run (``derandomize``) and leaves nothing behind: no
    deadline (a first torch call is slow), no example database, no health check (the strategies
    are the kit's, not the user's), nothing printed (the kit writes its own report)."""
    return settings(
        max_examples=max_examples,
        deadline=None,
        database=None,
        derandomize=derandomize,
        phases=phases,
        suppress_health_check=list(HealthCheck),
        print_blob=False,
        report_multiple_bugs=report_multiple_bugs,
        verbosity=Verbosity.quiet,
    )


@contextlib.contextmanager
def single_threaded(torch_used: bool = True) -> Iterator[None]:
    """Run torch on one thread while checking: the inputs are tiny, and on a loaded machine waking
    a pool of threads costs a thousand times more than the work itself. Without ``torch_used``
    nothing changes (and torch is not imported)."""
    if not torch_used:
        yield
        return
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


@contextlib.contextmanager
def without_local_constants() -> Iterator[None]:
    """Draw from the kit's strategies alone while searching.

    Hypothesis (6.131 and later) draws a few values from the literals it finds in every *local*
    module imported so far: the user's own code, an editable install, another test module. A
    derandomised check would then draw other inputs, and may shrink to another minimal case, after
    an unrelated import. The same code must get the same report, so while a search runs that pool is
    empty. This reaches into Hypothesis' internals (there is no public switch); where they are not
    as expected nothing is changed.
    """
    try:
        from hypothesis.internal.conjecture import providers
        from hypothesis.internal.constants_ast import Constants
    except ImportError:  # pragma: no cover - a Hypothesis without the pool
        yield
        return
    pool = getattr(providers, "_get_local_constants", None)
    cache: Any = getattr(getattr(providers, "CONSTANTS_CACHE", None), "cache", None)
    if pool is None or not hasattr(cache, "clear"):  # pragma: no cover - another layout
        yield
        return
    empty = Constants()
    # The cache keeps, per kind of draw, the constants allowed for it: computed from whichever pool
    # was in force when it was filled, so it is emptied on the way in and on the way out.
    cache.clear()
    providers._get_local_constants = lambda: empty
    try:
        yield
    finally:
        providers._get_local_constants = pool
        cache.clear()
