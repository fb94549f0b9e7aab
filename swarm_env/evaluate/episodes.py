"""Episodes: one run of a policy on a scenario (:func:`run_episode`), and the serial loop over many."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Container, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_env.scenario import Scenario, ScenarioError

from ._util import InputError, UserCodeError, is_user_object, json_ready, user_traceback
from .outcomes import DEFAULT_END_RULE, EndRule, Progress, final_outcome, swarm_reach
from .specs import as_scenario, policy_label, resolve_policy

__all__ = ["PAPER_FIGURES", "EpisodeOutcome", "episode_key", "play_episode", "run_episode", "evaluate"]


# Section 6 of the paper (its Table 1 of parameters was lost): ARs that maneuvered
# to cover the shape, simulated time to cover it, MATLAB wall time, figures.
PAPER_FIGURES: dict[str, dict[str, Any]] = {
    "paper-sphere": {"ars_moved": 66, "completion_time_s": 4115.0, "matlab_wall_s": 42.0,
                     "figures": "2-3"},
    "paper-sphere-rsc70": {"ars_moved": 34, "completion_time_s": 2323.0, "matlab_wall_s": 17.0,
                           "figures": "4-5"},
    "paper-box": {"ars_moved": 32, "completion_time_s": 1689.0, "matlab_wall_s": 16.0,
                  "figures": "6-7"},
    "paper-two-boxes": {"ars_moved": 46, "completion_time_s": 3116.0, "matlab_wall_s": 26.0,
                        "figures": "8-9"},
}

PROGRESS_EVERY = 200  # steps between progress-bar postfix updates


# ------------------------------------------------------------------- episodes
@dataclass
class EpisodeOutcome:
    """A finished episode: the JSON record and the recorder (series, positions, env)."""

    record: dict
    recorder: Any = field(repr=False)


def play_episode(policy: Any, scenario: Any = "paper-sphere", seed: int = 0, *,
                 overrides: Mapping[str, Any] | None = None, policy_name: str | None = None,
                 record_positions: bool = False, positions_every: int = 1,
                 progress: Callable[[dict, bool], None] | None = None,
                 replay: bool = False, end_rule: EndRule | None = DEFAULT_END_RULE) -> EpisodeOutcome:
    """Run one episode and keep the recorder (for plots); see :func:`run_episode`.

    ``progress(info, final)`` is called every few hundred steps with the team
    info (``final`` False) and once at the episode's end (``final`` True).
    With ``replay`` the env is also wrapped in :class:`swarm_env.wrappers.RecordReplay`
    (``outcome.recorder.env``), for :func:`write_replays`. ``end_rule`` ends an
    episode without progress (:mod:`swarm_env.evaluate.outcomes`); None runs it
    until the env ends it (or ``max_steps``).
    """
    import swarm_env
    from swarm_env.wrappers import MetricsRecorder, RecordReplay

    if isinstance(policy, str):
        policy_name = policy_name or policy
        policy = resolve_policy(policy)
    sc = as_scenario(scenario).with_overrides(**(overrides or {}))
    t0 = time.perf_counter()
    try:
        # The scenario's timeline (shape changes, failures) runs inside the env.
        env = swarm_env.parallel_env(scenario=sc)
        rec = MetricsRecorder(RecordReplay(env) if replay else env, record_positions=record_positions,
                              positions_every=positions_every)
        obs, _ = rec.reset(seed=seed)
    except ValueError as exc:
        if user_traceback(exc) is not None:
            raise  # a user's scenario code raised it: its traceback is shown (exit 3)
        _raise_if_users(exc, sc)
        # Configuration problems (bad numbers, an undeployable swarm) surface here.
        raise InputError(str(exc)) from None
    policy.reset(env, seed=seed)
    from swarm_env.policies import run_episode as run_loop

    acting = _CheckedActions(policy, policy_label(policy, policy_name), env) if is_user_object(policy) \
        else policy

    def report(_: Any) -> None:
        info = rec.last_info
        if progress is not None and info is not None and info["step"] % PROGRESS_EVERY == 0:
            progress(info, False)

    view, target = rec.view, rec.coverage_target
    # A shape the swarm cannot span is decided before any step is spent on it.
    unreachable = [swarm_reach(view, target)]
    watch = None if end_rule is None else Progress(end_rule, target, rec.last_info)

    def stop(info: dict) -> bool:
        if not env.agents:
            return False  # the env ended the episode itself
        if info["n_events"]:  # a failure or a new shape: the bound again
            unreachable[0] = swarm_reach(view, target)
            if unreachable[0] is not None:
                return True
        return watch is not None and watch.update(info, view.events_left)

    try:
        seen = [] if unreachable[0] is not None else run_loop(
            rec, acting, on_step=report if progress is not None else None, observations=obs, stop=stop)
    except ScenarioError as exc:
        _raise_if_users(exc, sc)
        raise
    info = seen[-1] if seen else rec.last_info
    summary = rec.summary()
    ended = None if watch is None else watch.ended
    outcome = final_outcome(running=bool(env.agents), truncated=summary["truncated"], info=info,
                            coverage=summary["coverage"], target=target, ended=ended,
                            unreachable=unreachable[0])
    if progress is not None and info is not None:
        progress(info, True)  # the episode's last state, whatever the redraw rate
    wall = time.perf_counter() - t0
    cfg = env.config
    record = {
        "scenario": sc.name,
        "policy": policy_label(policy, policy_name),
        "seed": int(seed),
        "n_agents": int(cfg.n_agents),
        "r_sc": float(cfg.r_sc),
        "noise": float(cfg.noise),
        "dt": float(cfg.dt),
        "max_speed": cfg.max_speed if isinstance(cfg.max_speed, float) else list(cfg.max_speed),
        "outcome": outcome,
        **summary,
        **({"ended_by": ended} if ended is not None else {}),
        **({"unreachable": unreachable[0]} if unreachable[0] is not None else {}),
        "wall_time_s": wall,
    }
    if sc.name in PAPER_FIGURES:
        record["paper"] = {k: v for k, v in PAPER_FIGURES[sc.name].items() if k != "figures"}
    return EpisodeOutcome(json_ready(record), rec)


def _raise_if_users(exc: ValueError, sc: Scenario) -> None:
    """A user's scenario hook returned a bad value (the env raised, not their code): exit 3."""
    if isinstance(exc, ScenarioError) and is_user_object(sc):
        raise UserCodeError(str(exc)) from None


class _CheckedActions:
    """A user's policy as the episode loop sees it: each action dict checked before the env gets it.

    The env would raise on a bad action too, but from inside its step; here
    the message names the policy, the step and the agent (:class:`UserCodeError`,
    exit status 3 in the CLI), and a dict that misses agents is refused rather
    than read as zero actions for them.
    """

    def __init__(self, policy: Any, label: str, env: Any):
        self.policy = policy
        self.label = label
        self.env = env
        self.steps = 0

    def act(self, observations: Mapping[str, Any]) -> Any:
        actions = self.policy.act(observations)
        self.steps += 1
        problem = _action_problem(actions, observations, self.env.agents)
        if problem is not None:
            raise UserCodeError(f"policy {self.label!r} returned bad actions at step {self.steps}: "
                                f"{problem}")
        return actions


def _action_problem(actions: Any, observations: Mapping[str, Any], alive: Sequence[str]) -> str | None:
    """What is wrong with one step's action dict, or None.

    Allowed: one (5,) array of finite real numbers for every alive agent; an
    agent that has just ended (its last observation is in ``observations``)
    may have one too.
    """
    from swarm_env.actions import ActionDict

    if not isinstance(actions, Mapping):
        return f"got {type(actions).__name__}: allowed a dict {{agent: (5,) array}}"
    agents = list(alive)
    keys = list(actions)
    if keys != agents:
        extra = [a for a in keys if a not in agents and a not in observations]
        if extra:
            return f"{extra[0]!r} is not an alive agent (alive: {len(agents)}, e.g. {agents[:3]})"
        missing = [a for a in agents if a not in actions]
        if missing:
            return (f"no action for {missing[0]!r}" + (f" and {len(missing) - 1} more" if len(missing) > 1
                                                       else "") + ": give one for every agent")
    arr = actions.stacked() if type(actions) is ActionDict else None
    if arr is None or arr.shape != (len(keys), 5):
        for a in keys:
            v = actions[a]
            try:
                x = np.asarray(v)
            except Exception:  # noqa: BLE001 - any object numpy cannot read is a bad action
                return f"action for {a!r} is {type(v).__name__}: allowed a (5,) array of numbers"
            if x.shape != (5,):
                return f"action for {a!r} has shape {x.shape}: allowed (5,)"
            if x.dtype.kind not in "fiu":
                return f"action for {a!r} has dtype {x.dtype}: allowed real numbers"
            if not np.all(np.isfinite(x)):
                return f"action for {a!r} contains NaN or inf: {x.tolist()}"
        return None
    if arr.dtype.kind not in "fiu":
        return f"actions have dtype {arr.dtype}: allowed real numbers"
    if not np.all(np.isfinite(arr)):
        bad = keys[int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0])]
        return f"action for {bad!r} contains NaN or inf"
    return None


def run_episode(policy: Any, scenario: Any = "paper-sphere", seed: int = 0, **kwargs: Any) -> dict:
    """Run one episode of ``policy`` and return its metrics record.

    Parameters
    ----------
    policy : Policy or str
        A policy object (``reset(env, seed)``, ``act(obs)``) or a registry name.
    scenario : str, Scenario, SwarmConfig or dict
        A name from :func:`scenario_choices` (``shape-change`` and ``failures``
        included), or env config keywords.
    seed : int
        Seeds the env (deployment, noise, coverage sample), the policy and the
        failure draw.
    **kwargs
        ``overrides`` (config keys on top of the scenario), ``policy_name``,
        ``record_positions``, ``positions_every``, ``progress`` (called with the
        team info every few hundred steps), ``replay``, ``end_rule``
        (:class:`~swarm_env.evaluate.outcomes.EndRule`, or None for none).

    Returns
    -------
    dict
        JSON-ready: scenario, policy, seed, n_agents, r_sc, noise, dt,
        max_speed, outcome (one of :data:`~swarm_env.evaluate.outcomes.OUTCOMES`:
        ``"formed"`` only when the coverage target was met; ``"incomplete"``,
        ``"unreachable"``, ``"stalled"``, ``"terminated"``, ``"truncated"``,
        ``"running"``), ``ended_by`` (``"held"`` or ``"stalled"``, when the end
        rule ended it), ``unreachable`` (the bound, when one excluded the target),
        the :meth:`MetricsRecorder.summary` keys (coverage, coverage_stderr,
        connected_all_steps, min_connected_fraction, completion_time_s,
        rendezvous_time_s, ars_moved, total_path_m, steps, phases, ...),
        wall_time_s, and ``paper`` (its figures) for the paper's scenarios.
    """
    return play_episode(policy, scenario, seed, **kwargs).record


def evaluate(policies: Mapping[str, Any], scenarios: Sequence[Scenario], seeds: Sequence[int], *,
             plot_groups: bool = False, positions_every: int = 1, show_progress: bool = True,
             replay: bool = False, skip: Container[tuple] = (),
             on_outcome: Callable[[EpisodeOutcome], None] | None = None) -> list[EpisodeOutcome]:
    """Run every policy on every scenario for every seed (policy-major order).

    With ``plot_groups`` the first episode of each (policy, scenario) keeps its
    positions for :func:`plot_formation`; the others keep only their series.
    With ``replay`` every episode is recorded for :func:`write_replays`.
    Episodes whose :func:`episode_key` is in ``skip`` are not run (``--resume``);
    ``on_outcome`` is called with each outcome as soon as its episode ends.
    """
    from tqdm import tqdm

    runs = [(p, s, seed) for p in policies for s in scenarios for seed in seeds
            if episode_key(p, s.name, seed) not in skip]
    out: list[EpisodeOutcome] = []
    with tqdm(total=len(runs), unit="episode", delay=1.0, file=sys.stderr, dynamic_ncols=True,
              disable=not show_progress) as bar:
        for name, sc, seed in runs:
            bar.set_description(f"{name} {sc.name} seed {seed}", refresh=False)

            last = [time.monotonic()]

            def progress(info: dict, final: bool = False, bar=bar, last=last) -> None:
                # At most one redraw a second (a log file gets a line per
                # redraw), and the episode's end.
                now = time.monotonic()
                if final or now - last[0] >= 1.0:
                    last[0] = now
                    bar.set_postfix_str(f"t={info['t']:.0f}s cov={info['coverage']:.3f}")

            first = seeds.index(seed) == 0
            out.append(play_episode(policies[name], sc, seed, policy_name=name,
                                    record_positions=plot_groups and first,
                                    positions_every=positions_every, progress=progress,
                                    replay=replay))
            if on_outcome is not None:
                on_outcome(out[-1])
            bar.update(1)
    return out


def episode_key(policy: str, scenario: str, seed: int) -> tuple[str, str, int]:
    """The identity of one episode of a sweep: (scenario, policy, seed), as its record has them."""
    return scenario, policy, int(seed)
