"""SIGTERM handled like Ctrl-C during a training run.

``kill PID``, a scheduler's preemption or a container stop sends SIGTERM, which by default ends
Python at once, without the ``checkpoints/last.zip`` that Ctrl-C writes. A run started in the
background from a script (``nohup ... &``) also ignores SIGINT, so SIGTERM is the only way to stop
it cleanly. :func:`sigterm_as_interrupt` turns SIGTERM into :class:`KeyboardInterrupt` for the
duration of a call, so the same ``except KeyboardInterrupt`` path saves the run.
"""

from __future__ import annotations

import functools
import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def sigterm_as_interrupt(func: Callable[P, R]) -> Callable[P, R]:
    """Decorate ``func`` so that SIGTERM raises :class:`KeyboardInterrupt` while it runs.

    The previous handler is restored afterwards. Outside the main thread (where Python cannot
    install signal handlers) ``func`` runs unchanged.
    """

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        if threading.current_thread() is not threading.main_thread():
            return func(*args, **kwargs)
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
        try:
            return func(*args, **kwargs)
        finally:
            signal.signal(signal.SIGTERM, previous)

    return wrapper
