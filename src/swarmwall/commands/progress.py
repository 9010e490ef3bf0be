"""Progress of the long commands: a live rich bar on a terminal, plain lines in a log.

``progress_bar`` takes the arguments of :class:`rich.progress.Progress` and returns one when its
console is a terminal; otherwise a :class:`LogProgress`, which has the methods the commands use
(``add_task``, ``advance``, ``update``, ``remove_task``, ``console``, ``tasks``) and prints a plain
line per task every 5% of its total or every minute, whichever comes first: done/total, elapsed
time, ETA. The first line comes once there is progress to show, so an error before the work starts
stays the only line. Task options and fields it reads: ``log=False`` (a detail such as the running
chunk: no lines), ``show_count=False`` (a total in internal units: the percentage alone), ``eta``
(text replacing the rate-based ETA) and ``extra`` (text appended).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rich.console import Console
from rich.progress import Progress

LOG_EVERY_FRACTION = 0.05
LOG_EVERY_S = 60.0


def status_console() -> Console:
    """The console of a command's progress and summary: stderr while stdout is a terminal (stdout
    stays for data), else stdout, so that ``swarmwall reproduce ... > log.txt`` shows both in the log."""
    return Console(stderr=True) if sys.stdout.isatty() else Console(highlight=False)


def progress_bar(*columns: Any, console: Console, disable: bool = False, **kwargs: Any) -> Progress | LogProgress:
    """A rich ``Progress(*columns, console=console, ...)`` on a terminal, else a ``LogProgress``."""
    if console.is_terminal:
        return Progress(*columns, console=console, disable=disable, **kwargs)
    return LogProgress(console, disable=disable)


def hms(seconds: float) -> str:
    s = int(round(max(seconds, 0.0)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


@dataclass
class _Task:
    description: str
    total: float | None
    completed: float
    fields: dict[str, Any]
    log: bool
    t0: float
    first: float  # completed when the task was added (a resumed run's done work)
    shown_at: float  # completed at the last line (or when added)
    shown_t: float  # the clock then


class LogProgress:
    """Plain progress lines for a console that is not a terminal (a log file, a pipe, CI)."""

    def __init__(self, console: Console, disable: bool = False, every_fraction: float = LOG_EVERY_FRACTION,
                 every_s: float = LOG_EVERY_S, clock: Callable[[], float] = time.monotonic):
        self.console = console
        self.disable = disable
        self.every_fraction = every_fraction
        self.every_s = every_s
        self.clock = clock
        self._tasks: dict[int, _Task] = {}
        self._next_id = 0

    @property
    def tasks(self) -> list[_Task]:
        """The tasks, in the order they were added (like rich's ``Progress.tasks``)."""
        return list(self._tasks.values())

    def __enter__(self) -> LogProgress:
        return self

    def __exit__(self, *exc: Any) -> None:
        pass

    def add_task(self, description: str, start: bool = True, total: float | None = 100.0, completed: float = 0,
                 visible: bool = True, log: bool = True, **fields: Any) -> int:
        tid = self._next_id
        self._next_id += 1
        now = self.clock()
        self._tasks[tid] = _Task(description, total, completed, dict(fields), log and visible, now, completed,
                                 shown_at=completed, shown_t=now)
        return tid

    def remove_task(self, task_id: int) -> None:
        self._tasks.pop(task_id, None)

    def advance(self, task_id: int, advance: float = 1) -> None:
        self.update(task_id, advance=advance)

    def update(self, task_id: int, *, total: float | None = None, completed: float | None = None,
               advance: float | None = None, description: str | None = None, **fields: Any) -> None:
        task = self._tasks[task_id]
        if total is not None:
            task.total = total
        if completed is not None:
            task.completed = completed
        if advance is not None:
            task.completed += advance
        if description is not None:
            task.description = description
        task.fields.update(fields)
        self._maybe_show(task_id)

    def _maybe_show(self, task_id: int) -> None:
        task = self._tasks[task_id]
        if self.disable or not task.log or task.completed == task.shown_at:
            return
        now = self.clock()
        total = task.total or 0.0
        done = total > 0 and task.completed >= total
        step_due = total > 0 and task.completed - task.shown_at >= self.every_fraction * total
        if not (done or step_due or now - task.shown_t >= self.every_s):
            return
        task.shown_at, task.shown_t = task.completed, now
        self.console.print(self.line(task, now), highlight=False, markup=False, soft_wrap=True)

    @staticmethod
    def _num(x: float) -> str:
        return f"{x:.0f}" if float(x).is_integer() or abs(x) >= 100 else f"{x:.1f}"

    def line(self, task: _Task, now: float) -> str:
        """``description: done/total (pct%), elapsed h:mm:ss, ETA h:mm:ss[, extra]``; with
        ``show_count=False``, ``description: pct%, ...``."""
        elapsed = now - task.t0
        pct = f"{100 * task.completed / task.total:.0f}%" if task.total else ""
        if task.fields.get("show_count", True):
            count = self._num(task.completed) + (f"/{self._num(task.total)}" if task.total else "")
            head = f"{count} ({pct})" if pct else count
        else:
            head = pct
        parts = [f"{task.description}: {head}", f"elapsed {hms(elapsed)}"]
        eta = task.fields.get("eta")
        if isinstance(eta, str) and eta:
            parts.append(eta)
        elif task.total:
            rate = (task.completed - task.first) / elapsed if elapsed > 0 else 0.0
            left = task.total - task.completed
            parts.append("ETA 0:00:00" if left <= 0 else (f"ETA {hms(left / rate)}" if rate > 0 else "ETA -:--:--"))
        extra = task.fields.get("extra")
        if isinstance(extra, str) and extra.strip():
            parts.append(extra.strip())
        return ", ".join(parts)
