"""mkdocs hook: the pages' generated parts, made from the code and the JSON files at build time.

A page asks for a generated part with a line of its own, ``<!-- gen: NAME -->`` (or
``<!-- gen: NAME ARGUMENT -->``); :func:`on_page_markdown` replaces the line with the Markdown
that ``GENERATORS[NAME]`` returns. The tables therefore cannot drift from what they describe:
the observation and state tables come from ``swarm_env/schema.py`` and ``swarm_env/engine/state.py``,
the configuration table from ``SwarmConfig``'s fields, the option tables from the argparse
parsers of ``evaluate.py`` and ``train.py``, the benchmark tables from ``docs/bench_*.json``.

:func:`on_files` records a few episodes of the paper's controller as interactive replays
(``RecordReplay``'s HTML viewer) and adds them to the site under ``episodes/``, so that no replay
is committed and the pages can link to them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
MARKER = re.compile(r"^<!-- gen: ([a-z0-9-]+)(?: (\S+))? -->$", re.MULTILINE)

# Where the benchmark JSON files were measured (they do not record it themselves).
MACHINE = "the development machine: 2 AMD EPYC cores (x86_64, Linux, CPython 3.11), shared with other work"

# The episodes recorded as replays into the site: (file name, scenario). Seed 0, paper policy.
REPLAYS = (("paper-sphere", "paper-sphere"), ("shape-change", "shape-change"), ("failures", "failures"))


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("``", "`").replace("\n", " ")


def _table(header: list[str], rows: list[list[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _num(x: float, digits: int = 0) -> str:
    return f"{x:,.{digits}f}"


# ----------------------------------------------------------------------------- observations
_BOUNDS = {"len1": "± r_sc", "len2": "± 2 r_sc", "unit": "[0, 1]", "id": "[-1, n_slots - 1]",
           "hops": "[-1, n_slots]", "speed": "[0, float32 max]", "free": "any finite float32"}


def obs_schema() -> str:
    """One row per observation key of ``OBS_SCHEMA``."""
    from swarm_env.schema import OBS_SCHEMA

    rows = []
    for f in OBS_SCHEMA:
        dims = f.shape[:-1] if len(f.columns) == 1 else f.shape
        shape = "(" + ", ".join(str(d) for d in dims) + ("," if len(dims) == 1 else "") + ")"
        cols = ", ".join(f"`{c.name}`" for c in f.columns) if len(f.columns) > 1 else "-"
        bounds = sorted({_BOUNDS[c.bound] for c in f.columns})
        scale = sorted({c.scale for c in f.columns if c.scale}) or ["-"]
        rows.append([f"`{f.key}`", shape, cols, ", ".join(bounds), ", ".join(scale), f.doc])
    return _table(["key", "shape", "columns (last axis)", "bounds", "`FlattenObservation` divides by",
                   "content"], rows)


def obs_columns() -> str:
    """The named-column enums of ``swarm_env.schema``."""
    from swarm_env import schema

    rows = []
    for name, key in (("SELF", "self"), ("CLOSE_FLAG", "close_flags"), ("CLOSE_HOPS", "close_hops"),
                      ("BROADCAST", "broadcast"), ("PARENT", "parents_rel / parents_id")):
        enum = getattr(schema, name)
        rows.append([f"`{name}`", f"`{key}`", ", ".join(f"`{m.name}` = {int(m)}" for m in enum)])
    return _table(["enum", "indexes the last axis of", "members"], rows)


def state_columns() -> str:
    """The centralised state's row layout, ``STATE_COLUMNS``, with the module's descriptions."""
    from swarm_env.engine import state

    doc = state.__doc__ or ""
    described = {}
    for line in doc.splitlines():
        m = re.match(r"^(\w+)\s+(\d+)\s+(.+)$", line.strip())
        if m:
            described[m[1]] = m[3]
    rows, start = [], 0
    for name, width in state.STATE_COLUMNS:
        cols = str(start) if width == 1 else f"{start}-{start + width - 1}"
        rows.append([cols, f"`{name}`", width, described.get(name, "")])
        start += width
    return _table(["columns", "name", "width", "content"], rows) + (
        f"\n\nA row has `STATE_ROW_DIM` = {state.STATE_ROW_DIM} entries.")


def action_layout() -> str:
    """The 5 entries of one AR's action, with the thresholds the core applies."""
    from swarm_env.engine.core import ACTION_DIM, FLOCK, SENSOR_OFF, SENSOR_ON

    rows = [["0-2", "velocity", "fraction of S_i per axis; the vector is norm-clipped to 1"],
            ["3", "sensor switch", f"> {SENSOR_ON}: switch on (EnableSensor of Algorithm 2); "
                                   f"< {SENSOR_OFF}: switch off; in between: keep"],
            ["4", "message", f"the leader's is broadcast to every AR next step (A4); > {FLOCK} means "
                             "*flock* (deployed ARs may move)"]]
    assert ACTION_DIM == 5
    return _table(["entry", "meaning", "how the env reads it"], rows) + (
        f"\n\nThe action space of every AR is `Box(-1, 1, ({ACTION_DIM},), float32)`.")


# ---------------------------------------------------------------------------- configuration
def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        return f"`{f.default!r}`"
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f"`{f.default_factory()!r}`"  # type: ignore[misc]
    return "required"


def config_table() -> str:
    """Every field of ``SwarmConfig``: name, type, default, the field's documentation."""
    from swarm_env.config import SwarmConfig

    rows = [[f"`{f.name}`", f"`{f.type}`" if isinstance(f.type, str) else f"`{f.type.__name__}`",
             _default(f), f.metadata.get("doc", "")] for f in dataclasses.fields(SwarmConfig)]
    return _table(["key", "type", "default", "meaning"], rows)


def config_doc() -> str:
    """``SwarmConfig``'s class docstring."""
    import inspect

    from swarm_env.config import SwarmConfig

    return inspect.cleandoc(SwarmConfig.__doc__ or "")


# --------------------------------------------------------------------------------- CLIs
def _options(parser: argparse.ArgumentParser) -> str:
    rows = []
    for action in parser._actions:
        if not action.option_strings or isinstance(action, argparse._HelpAction):
            continue
        flags = ", ".join(f"`{s}`" for s in action.option_strings)
        if action.nargs == 0:
            arg = ""
        else:
            arg = action.metavar or action.dest.upper()
        default = action.default
        shown = "" if default is None or default is False or default == argparse.SUPPRESS else f"`{default}`"
        text = re.sub(r"\s*\(default: [^()]*\)$", "", action.help or "")  # the column shows it
        rows.append([flags + (f" `{arg}`" if arg else ""), shown, text])
    return _table(["option", "default", "meaning"], rows)


def evaluate_options() -> str:
    """Every option of ``evaluate.py`` (``swarm_env.evaluate.options.build_parser``)."""
    from swarm_env.evaluate.options import build_parser

    return _options(build_parser())


def train_options() -> str:
    """Every option of ``train.py`` (``swarm_env.baselines.train.build_parser``)."""
    from swarm_env.baselines.train import build_parser

    return _options(build_parser())


def policy_names() -> str:
    """The registry's policies and the class each name builds."""
    from swarm_env.registry import POLICIES

    return _table(["name", "class"], [[f"`{name}`", f"`{path}`"] for name, path in POLICIES.items()])


def scenario_table() -> str:
    """Every registered scenario with the keys it sets."""
    from swarm_env.scenario import get_scenario, scenario_names

    rows = []
    for name in scenario_names():
        sc = get_scenario(name)
        cfg = dict(sc.config)
        keys = ", ".join(f"`{k}`" for k in cfg if k not in ("shape",))
        events = ", ".join(e.kind for e in sc.events) or "-"
        rows.append([f"`{name}`", cfg.get("n_agents", 100), cfg.get("r_sc", 50.0), cfg.get("noise", 1.0),
                     cfg.get("max_steps", 20_000), events, keys])
    header = ["name", "N", "r_sc (m)", "noise (m)", "max_steps", "timeline events", "keys it sets"]
    return _table(header, rows)


def include(path: str) -> str:
    """A Markdown file of the repository (an ``evaluate.py --markdown`` table), as it is."""
    return (ROOT / path).read_text().strip()


def model_cards() -> str:
    """The model card (``README.md``) of every shipped model, headings one level down."""
    from swarm_env.models import MODELS_DIR, model_names

    out = []
    for name in model_names():
        card = (MODELS_DIR / name / "README.md").read_text()
        out.append(re.sub(r"^(#+) ", lambda m: "#" + m[1] + " ", card, flags=re.MULTILINE).strip())
    return "\n\n".join(out)


# ----------------------------------------------------------------------------- benchmarks
def _load(name: str):
    return json.loads((DOCS / name).read_text())


def _rerun(command: str, json_file: str) -> str:
    return (f"Rerun: `{command}` (writes `docs/{json_file}`). Measured on {MACHINE}; compare figures "
            "of the same run only.")


def bench_env() -> str:
    """``docs/bench_env.json``: the ParallelEnv's throughput."""
    d = _load("bench_env.json")
    rows = []
    for r in d["swarm"]:
        label = _num(r["n"]) + ("" if r.get("density") == "constant"
                                else f" ({r['init_extent_m']:.0f} m cube)")
        rows.append([label, r["regime"], _num(r["env_steps_per_s"], 1), _num(r["agent_steps_per_s"]),
                     f"{1000 * r['reset_s']:.1f} ms"])
    peer = d.get("mpe2_simple_spread")
    if peer:
        rows.append([f"MPE2 `{peer['module']}`, N = {peer['n']}", "random", _num(peer["env_steps_per_s"], 1),
                     _num(peer["agent_steps_per_s"]), "—"])
    extra = (f"\n\nThe PettingZoo dict API alone at N = 100 (no simulation): "
             f"{_num(d['api_floor_steps_per_s_n100'])} env steps/s. Peak traced memory at N = 1,000: "
             f"{d['peak_traced_mib_n1000']:.1f} MiB.")
    return (_table(["N", "regime", "env steps/s", "agent-steps/s", "reset"], rows) + extra + "\n\n"
            + _rerun("python benchmarks/bench_env.py", "bench_env.json"))


def bench_vector() -> str:
    """``docs/bench_vector.json``: the batched env against the single one and VMAS."""
    d = _load("bench_vector.json")
    single = d["single_agent_steps_per_s"]
    rows = [[r["num_envs"], _num(r["agent_steps_per_s"]), f"{r['vs_single']:.2f}x"] for r in d["vector"]]
    one = d["vector_b64_one_thread"]
    rows.append(["64, one thread", _num(one), f"{one / single:.2f}x"])
    k = d.get("kernels_only")
    if k:
        rows.append([f"{k['num_envs']}, the kernels alone (bound)", _num(k["kernels_only_agent_steps_per_s"]),
                     f"{k['kernels_only_agent_steps_per_s'] / single:.2f}x"])
    extra = (f"\n\nThe single ParallelEnv of the same run: {_num(single)} agent-steps/s. VMAS `dispersion` "
             f"(64 envs x 100 agents, CPU): {_num(d['vmas_dispersion_b64'])} agent-steps/s. Resident memory "
             f"at B = 64: {d['rss_mib_b64']:.0f} MiB.")
    if k:
        extra += (f" The kernels alone take {k['kernel_us_alone']:.0f} µs per swarm-step on one core and "
                  f"{k['kernel_us_all_cores']:.0f} µs with all {k['cores']} cores busy.")
    if d.get("vector_of_bound") is not None and k:
        vmas = f" and {d['b64_vs_vmas']:.0f}x VMAS" if d.get("b64_vs_vmas") is not None else ""
        extra += (f" B = {k['num_envs']} ran at {100 * d['vector_of_bound']:.0f}% of the kernels-alone "
                  f"bound{vmas}"
                  + (f" (medians of the {d['rounds']} rounds' own ratios: each round measured "
                     "everything in turn)." if d["rounds"] > 1 else "."))
    return (_table(["B (swarms of 100 ARs)", "agent-steps/s", "x single env"], rows) + extra + "\n\n"
            + _rerun("python benchmarks/bench_vector.py --ceiling --rounds 3", "bench_vector.json"))


def bench_scale() -> str:
    """``docs/bench_scale.json``: large swarms."""
    d = _load("bench_scale.json")
    rows = [[r["api"], _num(r["n"]), _num(r["env_steps_per_s"], 1), f"{r['ms_per_step']:.1f}",
             f"{r['max_rss_mib']:.0f} MiB"] for r in d["rows"]]
    return (_table(["API", "N", "env steps/s", "ms per step", "max RSS"], rows)
            + f"\n\nMedian of {d['median_of']} repeats. "
            + _rerun("python benchmarks/bench_scale.py", "bench_scale.json"))


def _cpu_line(cpu: dict | None) -> str:
    """The CPU of a kernel measurement and the 8-lane paths it took (``bench_kernels.py``)."""
    if not cpu:
        return ""
    on = [name for key, name in (("compress_stores", "compress-stores"), ("gathers", "gathers"))
          if cpu.get(key)]
    return (f"Compiled for `{cpu['name']}`: the 8-lane " + (" and ".join(on) + " paths on. " if on else
            "paths off (no AVX-512: the plain loops). "))


def bench_kernels() -> str:
    """``docs/bench_kernels.json``: the kernels replayed on recorded inputs, before and after."""
    d = _load("bench_kernels.json")
    rows = []
    for r in d["recordings"]:
        cur, old = r["current"], r["against"] or {}
        total = cur["total"]
        # Per kernel (3% of the step or more) where each kernel is its own call, then the total.
        phases = [ph for ph in sorted(cur, key=lambda ph: -cur[ph])
                  if ph != "total" and cur[ph] >= 0.03 * total and "-split-" in r["recording"]]
        phases.append("total")
        for ph in phases:
            was = old.get(ph)
            rows.append([f"`{r['recording']}`", f"`{ph}`" if ph != "total" else "**total**",
                         "—" if was is None else f"{was:.1f}", f"{cur[ph]:.1f}",
                         "—" if was is None else f"{was / cur[ph]:.2f}x"])
    return (_table(["recording", "kernel", f"µs before ({d['against']})", f"µs after ({d['current']})",
                    "speed-up"], rows)
            + f"\n\nµs per swarm-step, per call the median of {d['repeats']} replays, summed. "
            + _cpu_line(d.get("cpu"))
            + _rerun("python benchmarks/bench_kernels.py --against DIR --json docs/bench_kernels.json",
                     "bench_kernels.json"))


def bench_train() -> str:
    """``docs/bench_train*.json``: PPO's agent-steps/s, updates included."""
    rows = []
    for name in ("bench_train.json", "bench_train_threads2.json", "bench_train_deepsets128_threads1.json",
                 "bench_train_deepsets128_threads2.json"):
        d = _load(name)
        for key, label in (("train_mlp", "MLP"), ("train_deepsets", "deep sets")):
            if key in d:
                rows.append([f"{label}, {d['net_arch']}", d["threads"], _num(d["timesteps"]), _num(d[key]),
                             _num(d["env_only"]), f"`docs/{name}`"])
    d = _load("bench_train.json")
    return (_table(["features, heads", "torch threads", "agent-steps per run", "agent-steps/s",
                    "env alone (random actions)", "file"], rows)
            + f"\n\nPPO on {d['scenario']}, {d['n_copies']} swarms of 100 ARs, "
            f"rollouts of {d['n_steps']} steps, "
            f"{d['n_epochs']} epochs, median of 3 runs. Rerun: `python benchmarks/bench_train.py --threads 2 "
            "--timesteps 150000 --net-arch 128,128 --extractors deepsets` (and `--threads 1`, "
            f"`--net-arch 64,64`). Measured on {MACHINE}.")


def bench_render() -> str:
    """``docs/bench_render.json``: rgb_array frames."""
    d = _load("bench_render.json")
    rows = [[_num(r["n_agents"]), _num(r["links"]), f"{r['before_ms']:.0f} ms", f"{r['after_ms']:.1f} ms",
             f"x{r['speedup']:.0f}", f"{r['after_first_ms']:.0f} ms"] for r in d["results"]]
    return (_table(["N", "links", f"per-line renderer ({d['before_rev']})", "now", "speed-up", "first frame"],
                   rows)
            + f"\n\n{d['results'][0]['size'][0]} x {d['results'][0]['size'][1]} pixels, median of "
            f"{d['repeats']} frames mid-episode of the paper policy. "
            + _rerun("python benchmarks/bench_render.py", "bench_render.json"))


def bench_sweep() -> str:
    """``docs/bench_sweep.json``: a sweep serially and on Ray."""
    d = _load("bench_sweep.json")
    rows = [["serial", f"{d['serial_s']:.1f} s", "1.00x"],
            [f"`--workers {d['workers']}`", f"{d['parallel_s']:.1f} s", f"{d['speedup']:.2f}x"]]
    return (_table(["run", "wall time", "speed-up"], rows)
            + f"\n\nThe sweep: `evaluate.py {' '.join(d['sweep'])}`; records identical but wall times: "
            f"{'yes' if d['records_identical'] else 'no'}. "
            + _rerun("python benchmarks/bench_sweep.py", "bench_sweep.json"))


def bench_paper_episode() -> str:
    """``docs/bench_paper_episode.json``: wall time of the paper's episodes."""
    rows = [[f"`{r['scenario']}`", f"{r['seeds'][0]}-{r['seeds'][-1]}", f"{r['wall_median_s']:.2f} s",
             f"{r['wall_max_s']:.2f} s", f"{r['paper_matlab_wall_s']} s"]
            for r in _load("bench_paper_episode.json")]
    return (_table(["scenario", "seeds", "wall, median", "wall, max", "the paper's MATLAB"], rows) + "\n\n"
            + _rerun("python benchmarks/bench_paper_episode.py", "bench_paper_episode.json"))


def bench_dynamics() -> str:
    """``docs/bench_dynamics.json``: env.step per dynamics at N = 100, ratio to Eq. (10) of the same run."""
    d = _load("bench_dynamics.json")
    rows = [[regime, f"`{name}`", f"{r['median_us']:.0f} us", f"{r['ratio']:.2f}x"]
            for regime, by_name in d["regimes"].items() for name, r in by_name.items()]
    return (_table(["regime", "dynamics", "env.step, median", "vs kinematic"], rows) + "\n\n"
            + _rerun("python benchmarks/bench_dynamics.py --out docs/bench_dynamics.json",
                     "bench_dynamics.json"))


def coverage_accuracy() -> str:
    """``docs/coverage_accuracy.json``: error of the coverage estimate against a 200,000-point reference."""
    rows = [[f"`{r['shape']}`", _num(r["samples"]), f"{r['mean_abs_error']:.4f}", f"{r['max_abs_error']:.4f}",
             r["trials"]] for r in _load("coverage_accuracy.json")]
    return (_table(["shape", "samples", "mean abs. error", "max abs. error", "trials"], rows) + "\n\n"
            + _rerun("python benchmarks/coverage_accuracy.py", "coverage_accuracy.json"))


def cold_start() -> str:
    """``docs/bench_cold_start.json``: the first run from a fresh wheel, no numba cache."""
    d = _load("bench_cold_start.json")
    labels = {"this tree": "this release", "against": "the release before"}
    def first(r: dict) -> str:
        return f"{r['first_step_s']:.1f} s" if "first_step_s" in r else "not measured"

    def kernels(r: dict) -> str:
        return "portable tier" if r.get("portable_tier") else "compiled on first use"

    rows = [[labels.get(k, k), kernels(r), first(r), f"{r['wall_s']:.1f} s", f"{r['cpu_s']:.1f} s"]
            for k, r in d["results"].items()]
    return (_table(["wheel", "kernels", "until the first episode step", "whole run (1 step), wall",
                    "CPU"], rows)
            + f"\n\nMedian of {d['repeats']} cold runs, interleaved. "
            + _rerun("python benchmarks/bench_cold_start.py --against <previous release tree> "
                     "--json docs/bench_cold_start.json", "bench_cold_start.json"))


def liveness() -> str:
    """``docs/liveness.json``: how the paper's controllers end, over random seeds and five shapes."""
    d = _load("liveness.json")
    seen = [o for o in ("formed", "incomplete", "unreachable", "stalled", "terminated", "truncated",
                        "running") if any(o in r["outcomes"] for r in d["rows"])]
    rows = [[f"`{r['policy']}`", f"`{r['scenario']}`", r["episodes"],
             *[r["outcomes"].get(o, 0) for o in seen], r["ended_by_rule"],
             f"{r['connected_all_steps']}/{r['episodes']}", _num(r["t_end_median_s"]),
             _num(r["t_end_max_s"])] for r in d["rows"]]
    seeds = sorted({s for r in d["rows"] for s in r["seeds"]})
    from swarm_env.evaluate.outcomes import DEFAULT_END_RULE

    gaps = ", ".join(f"`{sc}` {_num(g)} s" for sc, g in d.get("paper_gaps_s", {}).items())
    window = _num(DEFAULT_END_RULE.window_s)
    return (_table(["policy", "scenario", "episodes", *seen, "ended by the end rule",
                    "connected at every step", "t_end median (s)", "t_end max (s)"], rows)
            + f"\n\n{d['episodes']} episodes, seeds {seeds[0]}-{seeds[-1]}, "
            f"{d['wall_s'] / 60:.0f} min of episode wall time. "
            + (f"The paper's controller's longest time without progress (seed 0, `--gaps`): {gaps}; "
               f"the end rule's {window} s window exceeds them all. " if gaps else "")
            + _rerun(d["command"] + " --summary docs/liveness.json", "liveness.json"))


def rllib_result() -> str:
    """``docs/rllib_result.json``: RLlib's 15-minute run scored on held-out seeds."""
    d = _load("rllib_result.json")
    rows = []
    for key, label in (("deterministic", "rllib (deterministic: the Gaussian's mean)"),
                       ("stochastic", "rllib (stochastic, as trained)")):
        r = d[key]
        rows.append([label, f"{r['coverage_mean']:.3f} ± {r['coverage_sd']:.3f}, min {r['coverage_min']:.3f}",
                     f"{r['connected_all_steps']}/{r['episodes']}"])
    t = d["train"]
    return (_table(["policy", "coverage (mean ± sd, min)", "connected at every step"], rows)
            + f"\n\nTraining: `{d['command']}`: {t['wall_s']:.0f} s, {_num(t['timesteps'])} agent-steps, "
            f"{_num(t['episodes'])} episodes; scored on seeds {d['eval_seeds']}. Measured on {MACHINE}.")


def artefact_sizes() -> str:
    """The committed artefacts (models, images, JSON and CSV results), measured at build time."""
    import subprocess

    try:
        listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True)
        files = [ROOT / p for p in listed.stdout.splitlines()]
    except (OSError, subprocess.CalledProcessError):
        files = [p for p in ROOT.rglob("*") if p.is_file() and not {".venv", ".git"} & set(p.parts)]
    kinds = {"models (`.zip`)": (".zip",), "images (`.png`, `.gif`)": (".png", ".gif"),
             "results (`.json`, `.csv` under docs/, swarm_env/models/, tests/data/)": (".json", ".csv")}
    rows, total = [], 0
    for label, exts in kinds.items():
        top = ("docs", "swarm_env", "tests")
        chosen = [p for p in files if p.suffix in exts and p.is_file()
                  and (p.suffix not in (".json", ".csv") or p.relative_to(ROOT).parts[0] in top)]
        size = sum(p.stat().st_size for p in chosen)
        total += size
        rows.append([label, len(chosen), f"{size / 2**20:.1f} MiB"])
    rows.append(["**total**", "", f"**{total / 2**20:.1f} MiB**"])
    return _table(["artefacts", "files", "size"], rows)


GENERATORS: dict[str, Callable[..., str]] = {
    "obs-schema": obs_schema, "obs-columns": obs_columns, "state-columns": state_columns,
    "action-layout": action_layout, "config-table": config_table, "config-doc": config_doc,
    "evaluate-options": evaluate_options, "train-options": train_options, "policy-names": policy_names,
    "scenario-table": scenario_table, "include": include, "model-cards": model_cards,
    "bench-env": bench_env, "bench-vector": bench_vector, "bench-scale": bench_scale,
    "bench-kernels": bench_kernels, "bench-train": bench_train, "bench-render": bench_render,
    "bench-sweep": bench_sweep,
    "bench-paper-episode": bench_paper_episode, "coverage-accuracy": coverage_accuracy,
    "rllib-result": rllib_result, "liveness": liveness, "artefact-sizes": artefact_sizes,
    "cold-start": cold_start, "bench-dynamics": bench_dynamics,
}


def on_page_markdown(markdown: str, page, config, files) -> str:
    """Replace each ``<!-- gen: NAME [ARG] -->`` line with its generated Markdown."""
    def fill(m: re.Match) -> str:
        name, arg = m[1], m[2]
        if name not in GENERATORS:
            raise KeyError(f"{page.file.src_path}: unknown generated part {name!r} "
                           f"(one of {sorted(GENERATORS)})")
        return GENERATORS[name](arg) if arg else GENERATORS[name]()

    return MARKER.sub(fill, markdown)


def on_files(files, config):
    """Record the replays of :data:`REPLAYS` and add them to the site as ``episodes/NAME.html``."""
    from mkdocs.structure.files import File

    from swarm_env import evaluate

    with tempfile.TemporaryDirectory() as tmp:
        for name, scenario in REPLAYS:
            out = evaluate.play_episode("paper", scenario, 0, replay=True)
            path = Path(tmp) / f"{name}.html"
            evaluate.write_replays([out], str(path))
            files.append(File.generated(config, f"episodes/{name}.html", content=path.read_bytes()))
    return files

