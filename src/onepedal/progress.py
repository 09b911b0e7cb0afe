"""Progress bars of long jobs: on by default on a terminal, quiet in pipes and CI.

Every long job (``simulate_batch``, ``simulate_many``, ``compare``, sweeps, the assumption
study of ``reproduce --fit``) takes ``progress=None`` to mean "decide here", and decides
with :func:`enabled`. The bar goes to stderr, so stdout stays the job's (and a pipe's).
"""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from typing import Iterator

__all__ = ["enabled", "bar"]

_OFF = ("", "0", "false", "no", "off")


def enabled(progress: bool | None = None) -> bool:
    """Whether a job shows its progress bar.

    Parameters
    ----------
    progress : bool, optional
        ``True`` or ``False`` decides. ``None`` (the default of every job): the environment
        variable ``ONEPEDAL_PROGRESS`` (``1`` or ``0``) when set, else off under CI (the variable
        ``CI`` set, as GitHub Actions, GitLab and most CI services do) or ``TERM=dumb``, else on
        exactly when stderr is a terminal.

    Returns
    -------
    bool
    """
    if progress is not None:
        return bool(progress)
    forced = os.environ.get("ONEPEDAL_PROGRESS")
    if forced is not None and forced.strip() != "":
        return forced.strip().lower() not in _OFF
    if os.environ.get("CI", "").strip().lower() not in _OFF or os.environ.get("TERM") == "dumb":
        return False
    stream = sys.stderr
    return bool(stream is not None and hasattr(stream, "isatty") and stream.isatty())


class _Null:
    def advance(self, n: int = 1) -> None:  # noqa: D102 - a bar that shows nothing
        pass


class _Bar:
    def __init__(self, progress, task):
        self._p, self._t = progress, task

    def advance(self, n: int = 1) -> None:
        self._p.advance(self._t, n)


@contextmanager
def bar(total: int, description: str, progress: bool | None = None, unit: str = "runs",
        transient: bool = True, completed: int = 0) -> Iterator:
    """A rich progress bar on stderr (a no-op one when :func:`enabled` says no).

    Parameters
    ----------
    total : int
        Steps in all.
    description : str
        Text left of the bar.
    progress : bool, optional
        See :func:`enabled`.
    unit : str
        What a step is, shown after the count.
    transient : bool
        Remove the bar when the job ends.
    completed : int
        Steps already done (a resumed job).

    Yields
    ------
    object
        With ``advance(n)``.
    """
    if not enabled(progress):
        yield _Null()
        return
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TaskProgressColumn, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn(unit),
                  TaskProgressColumn(), TimeElapsedColumn(), TimeRemainingColumn(), transient=transient,
                  console=Console(stderr=True)) as p:
        yield _Bar(p, p.add_task(description, total=total, completed=completed))
