"""Score controllers on the swarm env and reproduce the paper's Section 6.

Examples
--------
::

    python evaluate.py --policy paper                      # paper-sphere, paper's figures beside ours
    python evaluate.py --policy paper --scenario all --episodes 5 --json out.json
    python evaluate.py --policy all --scenario all --markdown table.md --plot runs/fig.png
    python evaluate.py --policy paper --shape my_part.stl --rsc 20 --plot part.png
    python evaluate.py --policy paper --baseline tests/data/paper_baseline.json   # CI guard
    python evaluate.py --policy paper --replay runs/sphere.html   # interactive 3D replay (browser)
    python evaluate.py --policy paper --video runs/sphere.mp4 --video-fps 20 --video-duration 15

Every episode runs through :func:`run_episode` (reusable from tests and
benchmarks, like SB3's ``evaluate_policy``): the env is wrapped in
:class:`swarm_env.wrappers.MetricsRecorder`, the policy acts only through
``env.step``, and one JSON-ready record comes back.

Scenarios are the registered ``swarm_env.Scenario`` s (``--scenario NAME``)
or a user's own (``--scenario module:Class``); a scenario's timeline of world
events runs inside the env (:mod:`swarm_env.scenario`). Two presets are
multi-phase, their next event applied once the formation is complete (no
frontierPt left, some shapePt or coverage):

* ``shape-change``: sphere -> box -> two boxes (Sections 6.1.2-6.1.3); after
  each formation the next shape is given (``set_shape``);
* ``failures``: after the sphere is formed, 20 % of the deployed ARs (never
  the leader) are destroyed at random (seeded), then Algorithm 3 covers the
  holes with the ARs still waiting at the leader. The random draw is repeated
  (seeded) until the survivors stay one network, as Section 5 assumes (the
  ``N_h`` ARs left in the shape form a tree T); ``failure_partitioned`` in the
  phase record says when no such draw was found.

User files: ``--policy my_file:MyPolicy`` and ``--scenario my_file:MyScenario``
look for ``my_file.py`` in the current directory first (whichever of
``swarm-env evaluate``, ``python path/to/evaluate.py`` or
``python -m swarm_env.evaluate`` runs), then on the Python path;
``path/to/file.py:Class`` names a file anywhere. ``--policy list`` and
``--scenario list`` print the names.

Outputs: each run locks the paths it writes (``PATH.lock``, released when it
exits, however it exits): a second run on a path in use is refused. Two
outputs on one path are refused before anything runs. ``--json`` is written
first of all outputs, whole (a temporary file renamed): whatever fails after
the episodes, their records are kept. ``--resume`` and ``--baseline`` match
records by scenario, policy and seed *and* config: a scenario's full settings
(meshes by a hash of their content, not their file name) must agree.

Exit status:

* 0: success;
* 1: ``--baseline`` found a regression;
* 2: a usage or input error (unknown policy/scenario, bad mesh file, bad
  numbers, an output path in use): one line on stderr;
* 3: a user's own code (``--policy``/``--scenario module:Class``) raised, or
  its policy returned bad actions: one line, then the user's frames of the
  traceback, once;
* 130: interrupted (Ctrl-C): one line naming where the finished episodes are
  kept, to go on with ``--resume``.

The modules: :mod:`~swarm_env.evaluate.specs` (scenarios and policies by
name), :mod:`~swarm_env.evaluate.episodes` (:func:`run_episode`, the serial
loop), :mod:`~swarm_env.evaluate.sweep` (``--grid``, ``--resume``, Ray
workers), :mod:`~swarm_env.evaluate.report` (the table, ``--baseline``),
:mod:`~swarm_env.evaluate.media` (plots, replays, videos),
:mod:`~swarm_env.evaluate.options` (the arguments and their checks) and
:mod:`~swarm_env.evaluate.cli` (:func:`main`, which ``evaluate.py``,
``swarm-env evaluate`` and ``python -m swarm_env.evaluate`` run).
"""

from __future__ import annotations

from swarm_env.scenario import EVENT_SCENARIOS, PAPER_SCENARIOS, Event, Scenario, choose_failures

from ._util import InputError, UserCodeError
from .cli import main
from .episodes import PAPER_FIGURES, EpisodeOutcome, episode_key, evaluate, play_episode, run_episode
from .media import plot_coverage, plot_formation, write_replays, write_videos
from .options import Args, build_parser
from .outcomes import OUTCOMES, EndRule
from .report import DEFAULT_TOLERANCE, compare_to_baseline, load_results, results_table
from .specs import make_scenario, resolve_policy, scenario_choices
from .sweep import expand_grid, parse_grid, run_parallel, sweep_episode

__all__ = [
    "PAPER_SCENARIOS",
    "EVENT_SCENARIOS",
    "PAPER_FIGURES",
    "Event",
    "Scenario",
    "choose_failures",
    "EpisodeOutcome",
    "InputError",
    "UserCodeError",
    "make_scenario",
    "scenario_choices",
    "resolve_policy",
    "run_episode",
    "OUTCOMES",
    "EndRule",
    "play_episode",
    "evaluate",
    "compare_to_baseline",
    "results_table",
    "plot_formation",
    "plot_coverage",
    "write_replays",
    "write_videos",
    "DEFAULT_TOLERANCE",
    "Args",
    "build_parser",
    "episode_key",
    "load_results",
    "parse_grid",
    "expand_grid",
    "sweep_episode",
    "run_parallel",
    "main",
]
