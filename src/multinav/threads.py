"""How many threads a pipeline process computes on: ``OMP_NUM_THREADS``, one when it is unset.

Torch's and BLAS's pools otherwise take every core, and a sum split over another number of threads
rounds differently: the same seed would give other weights, or another last bit of an episode, on
a machine with more cores. So each stage holds its process to this count first thing
(:func:`multinav.params.load_stage_params`), and worker processes inherit it.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


def pipeline_threads() -> int:
    """``OMP_NUM_THREADS`` as a positive count, 1 when unset or empty."""
    value = os.environ.get("OMP_NUM_THREADS") or "1"
    try:
        count = int(value)
    except ValueError:
        raise ValueError(f"OMP_NUM_THREADS={value!r} is not a thread count") from None
    if count < 1:
        raise ValueError(f"OMP_NUM_THREADS={value!r} is not a thread count")
    return count


def hold_threads() -> int:
    """Hold this process (and the workers it starts) to :func:`pipeline_threads` threads."""
    from threadpoolctl import threadpool_limits

    count = pipeline_threads()
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, str(count))
    threadpool_limits(limits=count)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(count)
    return count


@contextmanager
def single_thread() -> Iterator[None]:
    """BLAS, OpenMP and torch's own pool held to one thread inside the block.

    threadpoolctl reaches the BLAS and OpenMP libraries but not torch's intra-op count, which torch
    fixes at import from ``OMP_NUM_THREADS``: a worker that runs a torch model (the policy expert)
    would otherwise compute on that many threads beside its siblings, on the same cores."""
    from threadpoolctl import threadpool_limits

    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch else None
    with threadpool_limits(limits=1):
        if torch:
            torch.set_num_threads(1)
        try:
            yield
        finally:
            if torch and before:
                torch.set_num_threads(before)


def worker_count(n_jobs: int) -> int:
    """The processes a ``n_jobs`` value (:data:`multinav.params.base.Workers`) asks for: itself, or every CPU for -1."""
    return (os.cpu_count() or 1) if n_jobs == -1 else n_jobs
