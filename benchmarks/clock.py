"""Timings that mean something on a shared machine: wall time, CPU time (this process and its
finished children: a stage that runs Blender or COLMAP in a subprocess counts) and the load average.

Every benchmark prints its times through this module, so that each figure carries the load it was
measured at (``Clock`` for a block, ``timed`` for seconds measured elsewhere, ``load`` for a header).
"""
from __future__ import annotations

import os
import resource
import time


def cpu_seconds() -> float:
    """User + system CPU of this process and of its children that have been waited for."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load {one:.1f} (5 min {five:.1f}) on {os.cpu_count()} cores"


def timed(wall: float, cpu: float | None = None) -> str:
    """``wall`` (and ``cpu``) seconds measured just now, with the present 1-minute load average."""
    return f"{wall:.2f} s wall{'' if cpu is None else f', {cpu:.2f} s CPU'}, load {os.getloadavg()[0]:.1f}"


class Clock:
    """``with Clock() as c: ...`` then ``c.wall``, ``c.cpu`` (s) and ``str(c)``."""

    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), cpu_seconds()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.wall
        self.cpu = cpu_seconds() - self.cpu
        self.load = os.getloadavg()[0]

    def __str__(self):
        return f"{self.wall:.2f} s wall, {self.cpu:.2f} s CPU, load {self.load:.1f}"
