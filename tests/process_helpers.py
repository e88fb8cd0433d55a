"""Waiting on events of child processes (a file appearing, a process ending) in the kill and
restart tests. Each wait ends on the event itself, or at once when the process it waits on has
ended without it; the one time limit, :data:`SAFETY_S`, only stops a hung test and is no guess of
how long a step takes, so a loaded machine makes these tests slower, never failing."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path
from typing import Callable, TypeVar

SAFETY_S = 1800.0
"""Limit of any one wait or subprocess in these tests: against a hang only."""
POLL_S = 0.05

T = TypeVar("T")


def tail(log: Path | None, n: int = 3000) -> str:
    """The last ``n`` characters of a process's log file (for failure messages)."""
    if log is None or not Path(log).exists():
        return ""
    return "\n--- output ---\n" + Path(log).read_text(errors="replace")[-n:]


def wait_until(condition: Callable[[], T], what: str, proc: subprocess.Popen | None = None,
               log: Path | None = None) -> T:
    """The first truthy value of ``condition()``, polled every :data:`POLL_S` s. Fails when
    ``proc`` ends before the event (it can no longer come) or after :data:`SAFETY_S`."""
    deadline = time.monotonic() + SAFETY_S
    while True:
        value = condition()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            value = condition()  # the event may have come just before the end
            if value:
                return value
            raise AssertionError(f"the process ended (exit status {proc.returncode}) before {what}{tail(log)}")
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} after {SAFETY_S:.0f} s (the safety limit){tail(log)}")
        time.sleep(POLL_S)


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, which has ended but not been reaped, does not)."""
    stat = Path(f"/proc/{pid}/stat")
    if Path("/proc/self/stat").exists():
        try:
            text = stat.read_text()
        except OSError:
            return False
        return text[text.rindex(")") + 2:].split()[0] != "Z"  # "pid (comm) state ...": comm may hold spaces
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def wait_for_exit(pid: int, what: str) -> None:
    """Wait until process ``pid`` (not necessarily a child of this one) has ended."""
    wait_until(lambda: not pid_alive(pid), f"the end of {what} (pid {pid})")


def tmp_owner(tmp: Path) -> int:
    """The PID of the job that owns temporary folder ``.tmp-<key>-<host>-<pid>``."""
    return int(Path(tmp).name.rsplit("-", 1)[1])
