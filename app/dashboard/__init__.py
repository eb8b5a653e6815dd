"""The viser dashboard: the rig, the aircraft, live plots, controls and status, in the browser.

It knows the live run only through :mod:`app.bus` (it reads finished frames from the
:class:`~app.bus.FrameBus` and posts commands); it never imports the runtime, the run or the
command line (``tests/test_architecture.py``).

- :mod:`.panel`: :class:`Dashboard` (the server, controls, status, refresh thread), ``run_dashboard``;
- :mod:`.plots`: the bounded plot history and the uPlot charts over it;
- :mod:`.scene`: the 3D rig and aircraft;
- :mod:`.access`: the Origin check and the per-run URL token;
- :mod:`.process`: the dashboard in a process of its own (:class:`DashboardProcess`; the child
  runs ``python -m app.dashboard``).
"""

from .panel import TUNABLES, Dashboard, SourceChoices, default_source_choices, run_dashboard, slider_range
from .plots import PlotHistory, PlotPanel
from .process import DASHBOARD_NICE, DashboardProcess

__all__ = [
    "DASHBOARD_NICE",
    "TUNABLES",
    "Dashboard",
    "DashboardProcess",
    "PlotHistory",
    "PlotPanel",
    "SourceChoices",
    "default_source_choices",
    "run_dashboard",
    "slider_range",
]
