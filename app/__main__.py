"""``python -m app`` is ``polarstar``."""

import sys

from app.cli import main

sys.exit(main())
