"""Train a learned controller: ``python train.py --help``.

The code is :mod:`swarm_env.baselines.train` (installed with the package, also run as
``swarm-env train`` or ``python -m swarm_env.baselines.train``); this file keeps the
repository's ``python train.py ...`` working.
"""

import os
import sys

from swarm_env.baselines.train import main

if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
