"""Dask clusters: connecting to a scheduler or starting a local cluster, with glibc's malloc
tuning on the workers."""

from __future__ import annotations

import contextlib

from .. import config
from ..errors import ClusterError


def connect(scheduler: str | None = None, workers: int | None = None):
    """A context manager giving a ``distributed.Client``: to the scheduler at ``scheduler``
    (``tcp://host:8786``), or to a new local cluster of ``workers`` processes with one thread
    each on the loopback interface; or None (in-process) when neither is given."""
    if scheduler is None and workers is None:
        return contextlib.nullcontext(None)
    if scheduler is not None and workers is not None:
        raise ClusterError("give either --scheduler or --workers, not both")
    if workers is not None and workers <= 0:
        raise ClusterError("--workers must be positive")
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ClusterError("running on a Dask cluster needs dask.distributed: "
                         "pip install 'raytrace[distributed]'") from None
    stack = contextlib.ExitStack()
    try:
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout=config.BATCH_CONNECT_TIMEOUT_SECONDS)
            except (OSError, TimeoutError, ValueError) as exc:
                raise ClusterError(f"cannot reach the Dask scheduler: {str(exc).splitlines()[0]}",
                                 scheduler) from None
            stack.enter_context(client)
        else:
            stack.enter_context(_fast_malloc_on_workers())
            cluster = stack.enter_context(LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None))
            client = stack.enter_context(Client(cluster))
    except BaseException:
        stack.close()
        raise

    @contextlib.contextmanager
    def managed():
        with stack:
            yield client
    return managed()


def _fast_malloc_on_workers():
    """Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536, which stops glibc from
    raising its mmap threshold: every large temporary array of a render is then mapped and
    unmapped afresh, and a frame took 1.6-1.8x as long (tools/bench_batch.py; 0.92-1.05 s
    against 0.58 s, the teapot at 640x480 on one thread). Workers of our LocalCluster keep the
    other settings and glibc's default."""
    import dask

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    return dask.config.set({"distributed.nanny.pre-spawn-environ": environ})
