"""Train a parameter-shared PPO policy for the swarm (stable-baselines3).

    python train.py --algo ppo --scenario curriculum --timesteps 200000 --seed 0 --out runs/ppo

Every AR is one sub-env of an SB3 ``VecEnv`` (:mod:`swarm_env.baselines.vec_env`): one
policy network, trained from each AR's own flat observation. Writes to
``--out``:

* ``model.zip``  the SB3 PPO model (``evaluate.py --policy ppo --model DIR/model.zip``)
* ``progress.csv`` the learning curve, one row per finished swarm episode
* ``curve.png``  that curve (coverage, connected episodes, team return)
* ``tb/``        TensorBoard logs (SB3's scalars plus ``swarm/*``)
* ``args.json``  the arguments, for reproduction

Arguments are the fields of :class:`Args`; ``--help`` lists them with their
docstrings. A bad value prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import ast
import csv
import dataclasses
import inspect
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ALGOS = ("ppo",)
EXTRACTORS = ("mlp", "deepsets")
BACKENDS = ("sb3", "rllib")
# Upper bounds of the network and of the env copies (see validate).
MAX_WIDTH = 4096
MAX_LAYERS = 8
MAX_COPIES = 256
CURVE_FIELDS = ("episode", "timesteps", "env_steps", "wall_s", "return", "length", "coverage",
                "connected_all", "n_alive")


@dataclass
class Args:
    algo: str = "ppo"
    """Learning algorithm; only 'ppo' (stable-baselines3 PPO with parameter sharing)."""
    scenario: str = "curriculum"
    """Scenario to train on: a registered name (swarm_env.scenario_names()) or module:Class; or
    several, comma-separated (SB3 only), for a curriculum over shapes: copy k trains on the
    (k mod count)-th (their observation spaces must agree, e.g. the three r_sc = 50 paper
    scenarios)."""
    timesteps: int = 200_000
    """Training budget in agent-steps (SB3 timesteps: one per AR per env step); >= 1."""
    seed: int = 0
    """Seed of the model, the training episodes and torch; >= 0."""
    out: str = "runs/ppo"
    """Output directory (created; an existing one is written into): model.zip, progress.csv,
    curve.png, tb/, args.json."""
    max_minutes: float = 0.0
    """Stop after this much wall-clock training time, minutes; 0 means no limit; >= 0."""
    n_copies: int = 1
    """Env copies stepped in lock-step; each contributes one sub-env per AR slot; 1..256."""
    n_steps: int = 256
    """PPO rollout length per sub-env (batch = n_steps * n_copies * ARs); >= 2."""
    batch_size: int = 512
    """PPO minibatch size in agent-steps; >= 2."""
    n_epochs: int = 5
    """PPO optimisation epochs per rollout; >= 1."""
    learning_rate: float = 3e-4
    """Adam learning rate; in (0, 1]."""
    gamma: float = 0.98
    """Discount factor per env step; in (0, 1]."""
    gae_lambda: float = 0.95
    """GAE lambda; in [0, 1]."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient; in [0, 100]."""
    log_std_init: float = -0.5
    """Initial log standard deviation of the Gaussian actions; in [-20, 5]."""
    net_arch: str = "128,128"
    """Hidden layer sizes of the policy and value networks, comma-separated; 1 to 8 layers of
    1..4096 units."""
    reward: str = "difference"
    """Per-AR reward: 'team' (the env's team reward) or 'difference' (coverage credit for the area only
    this AR covers; see baselines.vec_env)."""
    keys: str = "policy"
    """Observation keys: 'policy' (compact set, swarm_env.wrappers.flatten.POLICY_KEYS) or 'all'."""
    threads: int = 1
    """torch.set_num_threads (the machine has 2 shared cores); >= 1."""
    progress_every: int = 0
    """Print a progress line every this many episodes; 0 for quiet; >= 0."""
    backend: str = "sb3"
    """'sb3' (stable-baselines3, in this process) or 'rllib' (Ray RLlib PPO, new API stack: one
    module shared by every AR, the env's team reward for each AR; --reward, --n-copies and
    --log-std-init are SB3's; writes OUT/checkpoint for evaluate.py --policy rllib --model
    OUT/checkpoint; needs Ray RLlib, see the Training page of the docs)."""
    num_env_runners: int = 0
    """With --backend rllib: remote env runners (Ray actors, one CPU each) sampling in parallel;
    0 samples in the training process; 0..256."""
    extractor: str = "mlp"
    """Features before the policy and value heads: 'mlp' (the flat observation as it is) or
    'deepsets' (one shared network per closeAR row, pooled: baselines.deepsets)."""
    teacher: str = ""
    """Behaviour cloning before PPO: the controller to imitate through the env (a policy name such
    as 'concurrent' or 'paper', or module:Class); '' for none (baselines.imitation)."""
    bc_steps: int = 200
    """With --teacher: vector-env steps of demonstrations, each from --n-copies swarms; >= 1."""
    bc_epochs: int = 10
    """With --teacher: passes over the demonstrations; >= 1."""
    checkpoint_every: int = 0
    """Save OUT/checkpoints/model_<steps>_steps.zip every this many agent-steps; 0 for none; >= 0."""
    resume: str = ""
    """A model.zip (or checkpoint) to continue training from, instead of a new model; ''. The
    model keeps its network; PPO settings given with it (--learning-rate, --n-steps,
    --batch-size, --n-epochs, --gamma, --gae-lambda, --ent-coef) replace the model's."""
    max_steps: int = 0
    """Episode truncation in env steps for training (the scenario's own, e.g. 20,000 for the
    paper's, if 0); >= 0."""
    config: str = ""
    """Other SwarmConfig keys for the training swarms, as KEY=VALUE pairs separated by ';'
    (values parsed as JSON), e.g. 'reward_disconnect=20;noise=0.5'; ''."""
    safety: bool = False
    """Train through the connectivity safety layer (every AR keeps its leader-tree link:
    swarm_env.baselines.safety); score the model with evaluate.py --policy ppo-safe."""
    progress_bar: bool = False
    """Show SB3's progress bar (tqdm) over --timesteps."""
    residual: str = ""
    """Residual learning: the policy's actions are added to those of this controller (a
    registered name such as 'lloyd', or module:Class), and the network learns the correction;
    score the model with evaluate.py --policy ppo-residual (swarm_env.baselines.residual); ''."""
    given: tuple = dataclasses.field(default=(), metadata={"cli": False})
    """The fields set on the command line (filled by :func:`parse_args`; not an option). With
    --resume, those of :data:`RESUME_OVERRIDES` among them replace the resumed model's values."""


# PPO settings that --resume takes from the command line when given there (else the model's).
RESUME_OVERRIDES = ("n_steps", "batch_size", "n_epochs", "learning_rate", "gamma", "gae_lambda",
                    "ent_coef")
# Settings of the network itself, which a resumed model keeps: giving one with --resume is an error.
RESUME_FIXED = ("net_arch", "extractor", "log_std_init")


class ArgsError(ValueError):
    """A bad command-line value: reported in one line, no traceback."""


def _field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (the string literal after each field), cleanrl/tyro style."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line instead of usage + message
        raise ArgsError(message)


def build_parser(defaults: bool = True) -> argparse.ArgumentParser:
    """The CLI parser: one option per field of :class:`Args`, its help the field's docstring.

    ``defaults=False``: options left out are absent from the namespace (which tells the
    options given from the others).
    """
    docs = _field_docs(Args)
    parser = _Parser(prog="train.py", description=__doc__.split("\n\n")[0],
                     formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                     argument_default=None if defaults else argparse.SUPPRESS)
    types = {"int": int, "float": float, "str": str}
    for f in dataclasses.fields(Args):
        if not f.metadata.get("cli", True):
            continue
        flag = "--" + f.name.replace("_", "-")
        if f.type == "bool":
            parser.add_argument(flag, dest=f.name, action="store_true", help=docs.get(f.name, ""))
        else:
            kw = {"default": f.default} if defaults else {}
            parser.add_argument(flag, dest=f.name, type=types[f.type], help=docs.get(f.name, ""), **kw)
    return parser


def validate(args: Args) -> None:
    """Raise :class:`ArgsError` naming the argument and its allowed range."""
    from swarm_env.scenario import get_scenario, scenario_names

    def bad(name: str, allowed: str) -> None:
        raise ArgsError(f"--{name.replace('_', '-')}={getattr(args, name)!r} is invalid: allowed {allowed}")

    if args.algo not in ALGOS:
        bad("algo", f"one of {list(ALGOS)}")
    if args.backend not in BACKENDS:
        bad("backend", f"one of {list(BACKENDS)}")
    if not 0 <= args.num_env_runners <= MAX_COPIES:
        bad("num_env_runners", f"an integer in 0..{MAX_COPIES}")
    if args.backend == "sb3" and args.num_env_runners:
        raise ArgsError("--num-env-runners needs --backend rllib (SB3 steps --n-copies envs in one process)")
    if args.backend == "rllib" and args.n_copies != 1:
        raise ArgsError("--n-copies is SB3's: with --backend rllib use --num-env-runners")
    mix = scenarios(args)
    for name in mix:
        if ":" in name:  # a user's own scenario, module:Class
            try:
                get_scenario(name)
            except (ValueError, TypeError) as exc:
                raise ArgsError(f"--scenario: {exc}") from None
        elif name not in scenario_names():
            which = f", comma-separated ({name!r} is not)" if len(mix) > 1 else ""
            raise ArgsError(f"--scenario={args.scenario!r} is invalid: allowed one of "
                            f"{scenario_names()} or module:Class{which}")
    if len(mix) > 1 and args.backend != "sb3":
        raise ArgsError("--scenario with several names needs --backend sb3")
    if len(mix) > args.n_copies:
        raise ArgsError(f"--scenario names {len(mix)} scenarios: --n-copies must be at least that "
                        f"(got {args.n_copies})")
    for name, lo in (("timesteps", 1), ("seed", 0), ("n_copies", 1), ("n_steps", 2), ("batch_size", 2),
                     ("n_epochs", 1), ("threads", 1), ("progress_every", 0), ("bc_steps", 1),
                     ("bc_epochs", 1), ("checkpoint_every", 0), ("max_steps", 0)):
        if getattr(args, name) < lo:
            bad(name, f"an integer >= {lo}")
    # Each copy is a whole env built up front: 10**9 of them would hang, not fail.
    if args.n_copies > MAX_COPIES:
        bad("n_copies", f"an integer in 1..{MAX_COPIES}")
    if not args.max_minutes >= 0:
        bad("max_minutes", ">= 0")
    # "not (lo <= x <= hi)" rejects NaN too; inf is caught by the upper bound.
    if not 0 < args.learning_rate <= 1:
        bad("learning_rate", "a number in (0, 1]")
    if not 0 < args.gamma <= 1:
        bad("gamma", "a number in (0, 1]")
    if not 0 <= args.gae_lambda <= 1:
        bad("gae_lambda", "a number in [0, 1]")
    if not 0 <= args.ent_coef <= 100:
        bad("ent_coef", "a number in [0, 100]")
    # exp(-20) to exp(5): beyond, the Gaussian is a constant or pure noise for
    # actions in [-1, 1] (and non-finite values crash torch mid-training).
    if not -20 <= args.log_std_init <= 5:
        bad("log_std_init", "a number in [-20, 5]")
    if args.reward not in ("team", "difference"):
        bad("reward", "'team' or 'difference'")
    if args.keys not in ("policy", "all"):
        bad("keys", "'policy' or 'all'")
    if args.extractor not in EXTRACTORS:
        bad("extractor", "'mlp' or 'deepsets'")
    if args.extractor == "deepsets" and args.keys != "policy":
        bad("extractor", "'mlp' with --keys all (deepsets reads the policy keys' layout)")
    if args.residual:
        if args.teacher:
            raise ArgsError("--teacher and --residual do not go together: cloning fits whole "
                            "actions, a residual model outputs corrections")
        from swarm_env.registry import policy_class

        try:
            policy_class(args.residual)
        except (ValueError, TypeError) as exc:
            raise ArgsError(f"--residual: {exc}") from None
    if args.resume and not os.path.isfile(args.resume):
        bad("resume", "the path of an existing model.zip")
    try:
        sizes = [int(s) for s in args.net_arch.split(",")]
    except ValueError:
        sizes = []
    if not sizes or min(sizes) < 1 or max(sizes) > MAX_WIDTH or len(sizes) > MAX_LAYERS:
        bad("net_arch", f"1 to {MAX_LAYERS} comma-separated integers in 1..{MAX_WIDTH}, e.g. 128,128")
    if args.backend == "sb3":
        from swarm_env.config import SwarmConfig
        from swarm_env.scenario import get_scenario

        spaces = []
        for name in mix:
            try:  # every key and value checked now, not after minutes of set-up
                base = get_scenario(name).make_config()
                config = SwarmConfig.from_kwargs(**{**base, **config_overrides(args)})
            except (ValueError, TypeError) as exc:
                raise ArgsError(f"--config: {exc}") from None
            spaces.append((config.n_slots, config.r_sc))
        if len(set(spaces)) > 1:
            raise ArgsError(f"--scenario={args.scenario!r} is invalid: the scenarios of a mix must "
                            f"share n_slots and r_sc (one observation space); got {spaces}")
    from swarm_env._cli import check_output_dir

    try:  # before torch is imported and anything is trained
        check_output_dir(args.out, "--out")
    except ValueError as exc:
        raise ArgsError(str(exc)) from None


def scenarios(args: Args) -> list[str]:
    """The scenario names of ``--scenario`` (one, or a comma-separated mix)."""
    return [name.strip() for name in args.scenario.split(",")]


def config_overrides(args: Args) -> dict[str, Any]:
    """The SwarmConfig keys that ``--max-steps`` and ``--config`` set (checked by the config)."""
    from swarm_env.evaluate.options import InputError, config_pairs

    try:
        out = config_pairs([p for p in args.config.split(";") if p.strip()])
    except InputError as exc:
        raise ArgsError(str(exc)) from None
    if args.max_steps:
        out["max_steps"] = args.max_steps
    return out


def parse_args(argv: list[str] | None = None) -> Args:
    """Parse and validate ``argv``; :class:`ArgsError` for a value out of range."""
    ns = build_parser().parse_args(argv)
    given = tuple(sorted(vars(build_parser(defaults=False).parse_args(argv))))
    args = Args(**vars(ns), given=given)
    validate(args)
    return args


# ------------------------------------------------------------------ curve
def write_curve_png(csv_path: Path, png_path: Path, title: str = "") -> None:
    """Plot progress.csv: per-episode coverage, connected episodes and return vs timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    if rows:
        x = np.array([float(r["timesteps"]) for r in rows])
        cov = np.array([float(r["coverage"]) for r in rows])
        conn = np.array([float(r["connected_all"]) for r in rows])
        ret = np.array([float(r["return"]) for r in rows])
        w = max(1, len(rows) // 20)

        def smooth(y: np.ndarray) -> np.ndarray:
            # Trailing mean over w episodes (shorter at the start).
            c = np.cumsum(np.insert(y, 0, 0.0))
            idx = np.arange(1, len(y) + 1)
            lo = np.maximum(0, idx - w)
            return (c[idx] - c[lo]) / (idx - lo)

        ax = axes[0]
        ax.plot(x, cov, ".", alpha=0.25, color="C0", ms=3)
        ax.plot(x, smooth(cov), color="C0", label="coverage (final, per episode)")
        ax.plot(x, smooth(conn), color="C2", label="connected at every step (fraction)")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("agent-steps")
        ax.legend(loc="lower right", fontsize=8)
        ax = axes[1]
        ax.plot(x, ret, ".", alpha=0.25, color="C1", ms=3)
        ax.plot(x, smooth(ret), color="C1", label="team return")
        # A rare disconnected episode scores far below the rest; keep the bulk readable.
        lo, hi = np.percentile(ret, [2, 100])
        pad = 0.05 * max(hi - lo, 1e-6)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_xlabel("agent-steps")
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(title or "PPO learning curve", fontsize=10)
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------ train
def train(args: Args) -> dict[str, Any]:
    """Train and write the artefacts; returns a summary dict."""
    import numpy as np
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from swarm_env.baselines.ppo import OBS_SETTINGS_ATTR
    from swarm_env.baselines.vec_env import SwarmVecEnv

    import swarm_env
    from swarm_env.wrappers.flatten import OBS_KEYS, POLICY_KEYS

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=2) + "\n")
    keys = POLICY_KEYS if args.keys == "policy" else OBS_KEYS
    overrides = config_overrides(args)
    mix = scenarios(args)
    envs = [swarm_env.parallel_env(scenario=mix[k % len(mix)], agent_reward=args.reward, **overrides)
            for k in range(args.n_copies)]
    base = None
    if args.residual:
        from swarm_env.baselines.imitation import teacher_factory

        base = teacher_factory(args.residual)
    venv = SwarmVecEnv(envs, keys=keys, reward=args.reward, safety=args.safety, base=base)
    n_slots = venv.n_slots
    policy_kwargs: dict[str, Any] = dict(net_arch=[int(s) for s in args.net_arch.split(",")],
                                         log_std_init=args.log_std_init)
    if args.extractor == "deepsets":
        from swarm_env.baselines.deepsets import CloseARSetExtractor, extractor_kwargs

        policy_kwargs.update(features_extractor_class=CloseARSetExtractor,
                             features_extractor_kwargs=extractor_kwargs(venv.flattener.layout))
    if args.resume:
        from swarm_env.baselines.ppo import load_ppo

        # The PPO settings given on the command line replace the model's (e.g. a lower
        # learning rate to fine-tune); the others stay as the model was trained.
        model = load_ppo(args.resume, env=venv,
                         **{k: getattr(args, k) for k in RESUME_OVERRIDES if k in args.given})
        _check_resumed_model(args, model, policy_kwargs)
        model.tensorboard_log = str(out / "tb")
    else:
        model = PPO(
            "MlpPolicy", venv, n_steps=args.n_steps, batch_size=args.batch_size,
            n_epochs=args.n_epochs, learning_rate=args.learning_rate, gamma=args.gamma,
            gae_lambda=args.gae_lambda, ent_coef=args.ent_coef, seed=args.seed, device="cpu",
            verbose=0, tensorboard_log=str(out / "tb"), policy_kwargs=policy_kwargs)
    # Saved inside model.zip: PPOPolicy rebuilds the same observation layout.
    setattr(model, OBS_SETTINGS_ATTR, venv.flattener.settings())
    if args.residual:
        from swarm_env.baselines.residual import RESIDUAL_ATTR

        setattr(model, RESIDUAL_ATTR, args.residual)
    cloned = None
    if args.teacher:
        from swarm_env.baselines.imitation import clone, collect, teacher_factory

        t_bc = time.perf_counter()
        demos = collect(teacher_factory(args.teacher), venv.flattener, mix,
                        args.n_copies, args.bc_steps, seed=args.seed + 1_000_000, **overrides)
        losses = clone(model, demos, args.bc_epochs, seed=args.seed)
        cloned = {"teacher": args.teacher, "samples": int(len(demos.obs)),
                  "episodes": demos.episodes, "loss_first": round(losses[0], 5),
                  "loss_last": round(losses[-1], 5), "wall_s": round(time.perf_counter() - t_bc, 1)}
        model.save(out / "model_cloned.zip")
        print(f"behaviour cloning of {args.teacher}: {cloned}", flush=True)
    csv_path = out / "progress.csv"
    t0 = time.perf_counter()
    deadline = t0 + 60.0 * args.max_minutes if args.max_minutes > 0 else None

    class Curve(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.fh = open(csv_path, "w", newline="")
            self.writer = csv.DictWriter(self.fh, fieldnames=CURVE_FIELDS)
            self.writer.writeheader()
            self.n_episodes = 0

        def _on_step(self) -> bool:
            for info in self.locals["infos"][::n_slots]:
                ep = info.get("episode")
                if ep is None:
                    continue
                self.n_episodes += 1
                row = {"episode": self.n_episodes, "timesteps": self.num_timesteps,
                       "env_steps": self.num_timesteps // n_slots,
                       "wall_s": round(time.perf_counter() - t0, 2), "return": round(ep["r"], 4),
                       "length": ep["l"], "coverage": round(ep["coverage"], 4),
                       "connected_all": int(ep["connected_all"]), "n_alive": ep["n_alive"]}
                self.writer.writerow(row)
                self.logger.record_mean("swarm/coverage", ep["coverage"])
                self.logger.record_mean("swarm/connected_all", float(ep["connected_all"]))
                if args.progress_every and self.n_episodes % args.progress_every == 0:
                    self.fh.flush()
                    print(f"episode {self.n_episodes:5d}  steps {self.num_timesteps:8d}  "
                          f"{row['wall_s']:7.1f} s  coverage {ep['coverage']:.3f}  "
                          f"connected {int(ep['connected_all'])}  return {ep['r']:.2f}", flush=True)
            return deadline is None or time.perf_counter() < deadline

        def _on_training_end(self) -> None:
            self.fh.close()

    callbacks: list[BaseCallback] = [Curve()]
    if args.checkpoint_every:
        from stable_baselines3.common.callbacks import CheckpointCallback

        # SB3 counts its save frequency in calls, one per step of all sub-envs.
        callbacks.append(CheckpointCallback(max(1, args.checkpoint_every // venv.num_envs),
                                            str(out / "checkpoints"), name_prefix="model"))
    model.learn(total_timesteps=args.timesteps, callback=callbacks, tb_log_name="ppo",
                progress_bar=args.progress_bar, reset_num_timesteps=not args.resume)
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    venv.close()
    write_curve_png(csv_path, out / "curve.png",
                    title=f"PPO on {args.scenario} (seed {args.seed}, {model.num_timesteps} agent-steps, "
                          f"{wall / 60:.1f} min)")
    stats = venv.episode_stats
    last = stats[-max(1, len(stats) // 10):] if stats else []
    summary = {
        "scenario": args.scenario, "seed": args.seed, "timesteps": int(model.num_timesteps),
        "copies": [e.config.scenario.name for e in envs],
        "wall_s": round(wall, 3), "episodes": len(stats),
        "final_coverage_mean": float(np.mean([s["coverage"] for s in last])) if last else None,
        "final_connected_frac": float(np.mean([s["connected_all"] for s in last])) if last else None,
        "model": str(out / "model.zip"),
        "extractor": _extractor_name(model),
        "behaviour_cloning": cloned,
        "residual": args.residual or None,
        # What PPO ran with (a resumed model's own values where the command line left them).
        # (A learning-rate schedule, a callable, is left out.)
        "ppo": {k: getattr(model, k) for k in RESUME_OVERRIDES
                if isinstance(getattr(model, k), (int, float))},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _extractor_name(model: Any) -> str:
    """The ``--extractor`` an SB3 model was built with."""
    return "deepsets" if type(model.policy.features_extractor).__name__ == "CloseARSetExtractor" else "mlp"


def _check_resumed_model(args: Args, model: Any, asked: dict[str, Any]) -> None:
    """:class:`ArgsError` if the command line gives --resume a network, or a residual base
    controller, other than the model's."""
    from swarm_env.baselines.residual import RESIDUAL_ATTR

    saved = model.policy_kwargs
    have = {"net_arch": saved.get("net_arch"), "log_std_init": saved.get("log_std_init"),
            "extractor": _extractor_name(model)}
    want = {"net_arch": asked["net_arch"], "log_std_init": asked["log_std_init"], "extractor": args.extractor}
    for key in RESUME_FIXED:
        if key in args.given and have[key] != want[key]:
            raise ArgsError(f"--{key.replace('_', '-')}={getattr(args, key)!r} is invalid with --resume: "
                            f"the resumed model keeps its network ({key} {have[key]!r}); of PPO's settings "
                            f"{', '.join('--' + k.replace('_', '-') for k in RESUME_OVERRIDES)} can change")
    # A residual model's network outputs corrections to its base controller's actions:
    # trained on without that controller (or with another) it would learn something else.
    base = getattr(model, RESIDUAL_ATTR, None)
    if (base or "") != args.residual:
        raise ArgsError(f"--residual={args.residual!r} is invalid with --resume: the model was trained "
                        + (f"with --residual {base}" if base else "without --residual"))


def train_rllib(args: Args) -> dict[str, Any]:
    """Train PPO on RLlib (:mod:`baselines.rllib`) and write the artefacts; returns a summary dict.

    Writes ``checkpoint/`` (the algorithm, its shared module, and the
    observation settings), ``progress.csv`` (one row per training iteration
    that finished an episode: means over those episodes; ``return`` is RLlib's,
    summed over the ARs), ``curve.png``, ``args.json`` and ``summary.json``.
    """
    import logging

    import numpy as np
    import ray
    import torch
    from swarm_env.baselines.rllib import SETTINGS_FILE, ppo_config

    from swarm_env.scenario import get_scenario
    from swarm_env.wrappers.flatten import OBS_KEYS, POLICY_KEYS

    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=2) + "\n")
    keys = POLICY_KEYS if args.keys == "policy" else OBS_KEYS
    import swarm_env

    n_agents = swarm_env.parallel_env(scenario=get_scenario(args.scenario)).config.n_agents
    # SB3's batch, n_steps per AR slot: the same agent-steps per update for either backend.
    batch = args.n_steps * n_agents
    started = not ray.is_initialized()
    if started:  # the driver's learner and sampler, plus one CPU per remote env runner
        ray.init(num_cpus=args.num_env_runners + 1, include_dashboard=False, logging_level=logging.WARNING)
    config = ppo_config(args.scenario, keys, num_env_runners=args.num_env_runners, train_batch_size=batch,
                        minibatch_size=min(args.batch_size, batch), num_epochs=args.n_epochs,
                        lr=args.learning_rate, gamma=args.gamma, lambda_=args.gae_lambda,
                        entropy_coeff=args.ent_coef, hiddens=[int(s) for s in args.net_arch.split(",")],
                        seed=args.seed)
    t0 = time.perf_counter()
    deadline = t0 + 60.0 * args.max_minutes if args.max_minutes > 0 else None
    algo = config.build_algo()
    steps = episodes = 0
    rows: list[dict[str, Any]] = []
    csv_path = out / "progress.csv"
    try:
        with open(csv_path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=CURVE_FIELDS)
            writer.writeheader()
            while steps < args.timesteps and (deadline is None or time.perf_counter() < deadline):
                result = algo.train()
                runners = result.get("env_runners", {})
                steps = int(sum(runners.get("num_agent_steps_sampled_lifetime", {}).values()))
                done = int(runners.get("num_episodes_lifetime", episodes))
                if done > episodes and "swarm/coverage" in runners:
                    row = {"episode": done, "timesteps": steps,
                           "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0)),
                           "wall_s": round(time.perf_counter() - t0, 2),
                           "return": round(float(runners["episode_return_mean"]), 4),
                           "length": round(float(runners["episode_len_mean"]), 1),
                           "coverage": round(float(runners["swarm/coverage"]), 4),
                           "connected_all": round(float(runners["swarm/connected_all"]), 4),
                           "n_alive": round(float(runners["swarm/n_alive"]), 2)}
                    writer.writerow(row)
                    fh.flush()
                    rows.append(row)
                    if args.progress_every and len(rows) % args.progress_every == 0:
                        print(f"iteration {result['training_iteration']:4d}  episodes {done:5d}  steps "
                              f"{steps:8d}  {row['wall_s']:7.1f} s  coverage {row['coverage']:.3f}  "
                              f"connected {row['connected_all']:.2f}  return {row['return']:.2f}", flush=True)
                episodes = done
        wall = time.perf_counter() - t0
        checkpoint = out / "checkpoint"
        algo.save_to_path(str(checkpoint.resolve()))
    finally:
        algo.stop()
        if started:
            ray.shutdown()
    (checkpoint / SETTINGS_FILE).write_text(json.dumps({"keys": list(keys), "scale": True}) + "\n")
    write_curve_png(csv_path, out / "curve.png",
                    title=f"RLlib PPO on {args.scenario} (seed {args.seed}, {steps} agent-steps, "
                          f"{wall / 60:.1f} min; return summed over the ARs)")
    last = rows[-max(1, len(rows) // 10):] if rows else []
    summary = {
        "backend": "rllib", "scenario": args.scenario, "seed": args.seed, "timesteps": steps,
        "wall_s": round(wall, 1), "episodes": episodes,
        "final_coverage_mean": float(np.mean([r["coverage"] for r in last])) if last else None,
        "final_connected_frac": float(np.mean([r["connected_all"] for r in last])) if last else None,
        "model": str(checkpoint),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def main(argv: list[str] | None = None) -> int:
    """Run the CLI (``python train.py``, ``swarm-env train``, ``python -m swarm_env.baselines.train``).

    Parameters
    ----------
    argv : list of str, optional
        The arguments; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status: 0 trained, 2 a bad argument or a missing extra.
    """
    try:
        args = parse_args(argv)
    except ArgsError as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    try:
        import torch  # noqa: F401
        if args.backend == "sb3":
            import stable_baselines3  # noqa: F401
    except ImportError as exc:
        print(f"train.py: error: {exc.name} is not installed: pip install -e '.[rl]'", file=sys.stderr)
        return 2
    if args.backend == "rllib":
        try:
            import ray.rllib  # noqa: F401
        except ImportError as exc:
            print(f"train.py: error: --backend rllib needs Ray RLlib ({exc}): see docs/training.md, "
                  "'RLlib' for the install", file=sys.stderr)
            return 2
    try:
        summary = train(args) if args.backend == "sb3" else train_rllib(args)
    except ValueError as exc:  # e.g. a config value the env rejects
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
