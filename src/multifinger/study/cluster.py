"""Chunks of a study on Dask distributed (the optional extra ``multifinger[cluster]``).

A local cluster of ``workers`` processes on 127.0.0.1 (no dashboard), or an existing cluster
at ``scheduler`` (``tcp://HOST:8786``; its workers need multifinger installed).  Every chunk
is one task, retried when it raises; the scheduler moves the chunks of a worker that dies to
the others.  Results are handed back as they complete, in any order: the caller writes them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any


def _client(workers: int | None, scheduler: str | None):
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - the extra is optional
        raise SystemExit("--workers/--scheduler need Dask distributed: "
                         "pip install 'multifinger[cluster]'") from exc
    if scheduler:
        return Client(scheduler, timeout="30s"), None
    # no dashboard; the scheduler's health/metrics HTTP endpoint on a free loopback port
    # (not 8787: another cluster on this machine may hold it)
    cluster = LocalCluster(n_workers=int(workers or 1), threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, silence_logs=40,
                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
    return Client(cluster), cluster


def map_chunks(fn: Callable[..., Any], chunks: Sequence[tuple[Any, ...]], *,
               workers: int | None = None, scheduler: str | None = None,
               retries: int = 3) -> Iterator[Any]:
    """``fn(*args)`` for every args tuple of ``chunks`` on the cluster, yielded as each
    completes (a chunk that raises is retried ``retries`` times, then its error is raised)."""
    from distributed import as_completed

    client, cluster = _client(workers, scheduler)
    try:
        futures = [client.submit(fn, *args, retries=retries, pure=False) for args in chunks]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
