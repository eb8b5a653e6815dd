"""The dashboard process's entry: ``python -m app.dashboard FD NICE`` (started by
:class:`~app.dashboard.process.DashboardProcess`, talking over the socket ``FD``)."""

import sys

from .process import _main

sys.exit(_main(sys.argv))
