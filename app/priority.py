"""Real-time scheduling of the threads of a live run's process.

The 10 ms loop thread runs ``SCHED_FIFO`` (:func:`app.run.realtime`). Every other thread of the
same process that runs Python takes the GIL, and while it holds it the loop cannot run a tick. A
thread at normal priority can be preempted by another program (a browser rendering the dashboard)
while it holds the GIL, and then the loop waits until the scheduler gives that thread a core again:
milliseconds, a late tick. A thread at ``SCHED_FIFO`` is never preempted by a program at normal
priority, so it drops the GIL within the switch interval when the loop asks for it.

So the threads that keep running beside the loop run ``SCHED_FIFO`` too when the loop does: the
dashboard bridge one below the loop, the CSV writer at :data:`HELPER_RT_PRIORITY`, above every
program at normal priority and below the loop and the bridge. ``SCHED_RESET_ON_FORK``: what such a
thread starts runs at normal priority.
"""

from __future__ import annotations

import os

#: ``SCHED_FIFO`` priority of a helper thread of a real-time run (the CSV writer): above every
#: program at normal priority, below the loop thread and the dashboard bridge.
HELPER_RT_PRIORITY = 1

#: the flag that keeps a thread's ``SCHED_FIFO`` from the threads and processes it starts (0 where the OS has none)
RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0)


def set_fifo(priority: int) -> None:
    """``SCHED_FIFO`` at ``priority`` (1-99) for the calling thread, not inherited by the threads and
    processes it starts. Raises OSError when the OS refuses (root, CAP_SYS_NICE or an RLIMIT_RTPRIO
    >= ``priority`` are needed), AttributeError where the OS has no such call."""
    os.sched_setscheduler(0, os.SCHED_FIFO | RESET_ON_FORK, os.sched_param(int(priority)))


def try_fifo(priority: int | None) -> bool:
    """:func:`set_fifo`, quietly: False when ``priority`` is None or the OS refuses (the loop's own
    request is the one that reports a refusal)."""
    if priority is None:
        return False
    try:
        set_fifo(priority)
    except (AttributeError, OSError, ValueError):
        return False
    return True
