"""How a kit's search runs: Hypothesis' settings, and torch on one thread meanwhile."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence

from hypothesis import HealthCheck, Phase, Verbosity, settings

__all__ = ["search_settings", "single_threaded"]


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
