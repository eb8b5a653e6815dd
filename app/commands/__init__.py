"""Sub-commands of ``polarstar`` (see :mod:`app.cli`)."""
