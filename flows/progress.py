"""Progress a user sees on a terminal: one line per stage with a bar, nothing when piped or with --json.

Stages report through :func:`report` whether anyone listens; the command line listens
(:func:`on_terminal`) only when standard error is a terminal and the output is not JSON. Flows
report from the flow function, so a local run shows its stages and a remote one stays silent.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["on_terminal", "report"]

Listener = Callable[[str, int, int, str], None]
_listener: Listener | None = None


def report(stage: str, done: int, total: int, detail: str = "") -> None:
    """``done`` of ``total`` steps of ``stage`` are finished; ``detail`` names the current one."""
    if _listener is not None:
        _listener(stage, done, total, detail)


@contextmanager
def on_terminal(enabled: bool = True) -> Iterator[None]:
    """Show the stages' progress on standard error while inside, when it is a terminal and ``enabled``."""
    global _listener
    if not (enabled and sys.stderr.isatty()):
        yield
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bars = Progress(
        TextColumn("{task.description:<18}"),
        BarColumn(bar_width=24),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[detail]}"),
        transient=True,
        console=None,
        redirect_stdout=False,
        redirect_stderr=False,
    )
    tasks: dict[str, int] = {}

    def listen(stage: str, done: int, total: int, detail: str) -> None:
        if stage not in tasks:
            tasks[stage] = bars.add_task(stage, total=total, detail=detail)
        bars.update(tasks[stage], completed=done, total=max(total, done), detail=detail[:60])

    with bars:
        _listener = listen
        try:
            yield
        finally:
            _listener = None
