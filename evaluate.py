"""Score controllers on the swarm env and reproduce the paper's Section 6: ``python evaluate.py --help``.

The code is the package :mod:`swarm_env.evaluate` (installed with swarm-env,
also run as ``swarm-env evaluate`` or ``python -m swarm_env.evaluate``); this
file keeps the repository's ``python evaluate.py ...`` working.
"""

import sys

from swarm_env.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
