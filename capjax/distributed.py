r"""Batches on a Dask cluster: `client_for(workers, scheduler)` and `map_ordered(fn, chunks, client)`.

capjax does not run its own pool: a batch (cells of a fit, cases of a sweep) is cut into chunks,
each chunk is one `dask.distributed` task, and the results come back in the chunks' order.

- no `workers` and no `scheduler`: no client, everything runs in this process (as without Dask);
- `workers=K`: a `distributed.LocalCluster` of K single-threaded worker processes on this machine,
  closed when the `with` block ends;
- `scheduler="tcp://host:8786"`: an existing cluster (its workers must have capjax installed).

Each worker compiles once per chunk shape and keeps its compiled functions for the next chunk
(the tasks of one batch run the same function); with the persistent compilation cache in a
folder the workers share (`capjax.cache`, the environment variable is passed on) a worker loads
what another compiled. A worker that dies has its task rerun elsewhere (`retries`, Dask's own).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from .cache import ENV as CACHE_ENV


def check_workers(workers: int | None, scheduler: str | None, where: str = "--workers") -> None:
    """`workers` (None or an int >= 1) and `scheduler` (None or an address), not both; a ValueError naming them."""
    if workers is not None and scheduler is not None:
        raise ValueError(f"{where} starts a local cluster and --scheduler connects to one: give one of them")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 1024):
        raise ValueError(f"{where}: the number of worker processes must be an integer in 1..1024, got {workers!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise ValueError(f"--scheduler: expected an address such as tcp://host:8786, got {scheduler!r}")


@contextlib.contextmanager
def client_for(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """The `distributed.Client` of a batch, or None (in-process) when neither is given; see the module."""
    check_workers(workers, scheduler)
    if workers is None and scheduler is None:
        yield None
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError as e:  # pragma: no cover - a dependency of capjax
        raise ValueError(f"--workers/--scheduler need dask.distributed ({e})") from None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as e:
            raise ValueError(f"--scheduler: cannot connect to {scheduler} ({e})") from None
        with client:
            yield client
        return
    env = {k: v for k, v in os.environ.items() if k == CACHE_ENV or k.startswith(("JAX_", "XLA_"))}
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,  # pyright: ignore[reportArgumentType]  (None disables it, as documented)
            env=env,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def map_ordered(
    fn: Callable[[Any], Any],
    chunks: Sequence[Any],
    client: Any = None,
    *,
    retries: int = 2,
    on_done: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """`[fn(c) for c in chunks]`, on `client`'s workers when given (one task per chunk, each rerun up
    to `retries` times if its worker dies), else in this process. `on_done(i, result)` is called as
    chunk i finishes (completion order: a progress bar, or writing results as they come); the list
    returned is in the chunks' order. An exception raised by `fn` itself is re-raised (make `fn`
    catch what belongs to one cell, so that one bad cell does not stop the others)."""
    if client is None:
        out = []
        for i, c in enumerate(chunks):
            r = fn(c)
            if on_done is not None:
                on_done(i, r)
            out.append(r)
        return out
    from distributed import as_completed

    futures = client.map(fn, list(chunks), retries=retries, pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    out: list[Any] = [None] * len(futures)
    for fut in as_completed(futures):
        i = index[fut.key]
        out[i] = fut.result()
        if on_done is not None:
            on_done(i, out[i])
    return out


def chunked(items: Sequence[Any], size: int) -> list[list[Any]]:
    """`items` cut into consecutive chunks of at most `size` (the last may be shorter)."""
    if size < 1:
        raise ValueError(f"chunk size must be >= 1, got {size}")
    return [list(items[i : i + size]) for i in range(0, len(items), size)]


__all__ = ["check_workers", "chunked", "client_for", "map_ordered"]
