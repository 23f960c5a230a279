"""Per-camera work in threads: numpy's array operations (projections, z-buffers, gathers) run
without the GIL, so the cameras of a bake or its quality re-render use every core. Results come
back in input order, so the outcome does not depend on scheduling."""
from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")


def workers(n_items: int) -> int:
    """Threads for ``n_items`` independent jobs: one each, at most one per core."""
    return max(1, min(n_items, os.cpu_count() or 1))


def pool(n_items: int) -> Executor:
    return ThreadPoolExecutor(max_workers=workers(n_items))


def thread_map(fn: Callable[..., T], *items: Iterable) -> list[T]:
    """``[fn(*args) for args in zip(*items)]``, the calls run in threads."""
    args = list(zip(*items))
    if len(args) <= 1:
        return [fn(*a) for a in args]
    with pool(len(args)) as executor:
        return list(executor.map(lambda a: fn(*a), args))
