"""``python -m swarm_env.evaluate ...``: the same CLI as ``evaluate.py`` and ``swarm-env evaluate``."""

import sys

from .cli import main

sys.exit(main())
