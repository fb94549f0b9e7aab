"""Pictures of finished episodes: the paper's figures (``--plot``), HTML replays, GIF/MP4 videos."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from ._util import ensure_dir
from .episodes import EpisodeOutcome

__all__ = ["plot_formation", "plot_coverage", "write_replays", "write_videos"]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_formation(outcomes: Sequence[EpisodeOutcome], path: str) -> str:
    """Figures 2-9 of the paper: each maneuvering AR's path and the final positions, with the shape.

    One 3D panel per outcome (rows: policies, columns: scenarios). Paths are
    drawn from the last phase's rendezvous (or start) on, for the ARs that
    maneuvered in that phase; deployed ARs are blue diamonds, the leader a star.
    """
    from swarm_env.rendering import draw_swarm

    plt = _pyplot()
    pols = list(dict.fromkeys(o.record["policy"] for o in outcomes))
    scens = list(dict.fromkeys(o.record["scenario"] for o in outcomes))
    # Rows are policies; a single policy's scenarios wrap after three panels.
    ncol = len(scens) if len(pols) > 1 else min(3, len(scens))
    nrow = len(pols) * -(-len(scens) // ncol)
    fig = plt.figure(figsize=(4.6 * ncol, 4.4 * nrow), dpi=100)
    for o in outcomes:
        rec, r = o.record, o.recorder
        env = w = r.view
        panel = pols.index(rec["policy"]) * len(scens) + scens.index(rec["scenario"])
        ax = fig.add_subplot(nrow, ncol, panel + 1, projection="3d")
        trails = moved = None
        if r.record_positions:
            idx, pos = r.positions()
            last = r.phases[-1]
            first = last["rdv_index"] if last["rdv_index"] is not None else last["start"]
            keep = idx >= first
            trails = pos[keep].astype(np.float64) if keep.sum() > 1 else None
            moved = last["moved"] & w.alive
        done = rec["completion_time_s"]
        when = f"covered at {done:.0f} s" if done is not None else f"not covered ({rec['t_end_s']:.0f} s)"
        title = (f"{rec['policy']} / {rec['scenario']} (seed {rec['seed']})\n"
                 f"coverage {rec['coverage']:.3f}, {rec['ars_moved']} ARs moved, {when}")
        draw_swarm(ax, env.shape, w.pos, w.alive, w.sensing, None, trails, moved, title=title)
    fig.tight_layout()
    ensure_dir(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_coverage(outcomes: Sequence[EpisodeOutcome], path: str) -> str:
    """Coverage over simulated time, one panel per scenario, one line per policy (first seed)."""
    plt = _pyplot()
    scens = list(dict.fromkeys(o.record["scenario"] for o in outcomes))
    ncol = min(3, len(scens))
    nrow = -(-len(scens) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.0 * ncol, 3.6 * nrow), squeeze=False, dpi=100)
    seen: set[tuple[str, str]] = set()
    targets = {o.record["scenario"]: o.recorder.coverage_target for o in outcomes}
    for o in outcomes:
        key = (o.record["policy"], o.record["scenario"])
        if key in seen:
            continue
        seen.add(key)
        s = o.recorder.series()
        ax = axes.flat[scens.index(key[1])]
        ax.plot(s["t"], s["coverage"], label=key[0], linewidth=1.2)
    for k, ax in enumerate(axes.flat):
        if k >= len(scens):
            ax.axis("off")
            continue
        ax.axhline(targets.get(scens[k], 0.99), color="0.5", linestyle=":", linewidth=0.8)
        ax.set_title(scens[k], fontsize=10)
        ax.set_xlabel("simulated time [s]")
        ax.set_ylabel("coverage")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    ensure_dir(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def write_replays(outcomes: Sequence[EpisodeOutcome], path: str) -> list[str]:
    """Write each recorded episode as a self-contained HTML replay (see ``RecordReplay``).

    One outcome goes to ``path``; several to ``<stem>-<policy>-<scenario>-s<seed><ext>``.

    Returns
    -------
    list of str
        The files written.
    """
    def write(o: EpisodeOutcome, target: str, replay: Any) -> None:
        rec = o.record
        done = rec["completion_time_s"]
        when = f"covered at {done:.0f} s" if done is not None else f"not covered ({rec['t_end_s']:.0f} s)"
        title = (f"{rec['policy']} / {rec['scenario']} (seed {rec['seed']}, N = {rec['n_agents']}): "
                 f"coverage {rec['coverage']:.3f}, {rec['ars_moved']} ARs moved, {when}")
        # The chart shows the recorder's coverage (the record's figure), not the env's cheaper estimate.
        replay.write_html(target, title=title, series=o.recorder.series())

    return _write_each(outcomes, path, ".html", write)


def write_videos(outcomes: Sequence[EpisodeOutcome], path: str, fps: float = 15.0,
                 duration: float = 10.0) -> list[str]:
    """Write each recorded episode as a GIF or MP4 animation (see :func:`swarm_env.video.write_video`).

    Names and return value as :func:`write_replays`; ``fps`` frames per second,
    ``duration`` seconds each.
    """
    from swarm_env.video import write_video

    def write(o: EpisodeOutcome, target: str, replay: Any) -> None:
        rec = o.record
        wanted = int(round(fps * duration))
        if replay.n_records < wanted:  # write_video spreads the states it has, one a frame
            print(f"evaluate.py: note: {target} is {replay.n_records / fps:.3g} s, shorter than "
                  f"--video-duration {duration:g}: the episode recorded {replay.n_records} states "
                  f"({wanted} frames asked at {fps:g} fps)", file=sys.stderr)
        write_video(replay, target, fps=fps, duration=duration,
                    title=f"{rec['policy']} / {rec['scenario']} (seed {rec['seed']})")

    return _write_each(outcomes, path, ".mp4", write)


def _write_each(outcomes: Sequence[EpisodeOutcome], path: str, ext: str,
                write: Callable[[EpisodeOutcome, str, Any], None]) -> list[str]:
    """``write(outcome, target, replay)`` for every recorded outcome; the targets written."""
    targets = []
    for o, target, replay in _recorded(outcomes, path, ext):
        write(o, target, replay)
        targets.append(target)
    return targets


def _recorded(outcomes: Sequence[EpisodeOutcome], path: str,
              default_ext: str) -> Iterator[tuple[EpisodeOutcome, str, Any]]:
    """(outcome, file name, its RecordReplay) of each outcome: ``path`` for one, else numbered."""
    from swarm_env.wrappers import RecordReplay

    stem, ext = os.path.splitext(path)
    for o in outcomes:
        env = o.recorder
        while not isinstance(env, RecordReplay):
            env = getattr(env, "env", None)
            if env is None:
                raise ValueError("an outcome was not recorded: run it with replay=True")
        rec = o.record
        target = path if len(outcomes) == 1 else (
            f"{stem}-{rec['policy']}-{rec['scenario']}-s{rec['seed']}{ext or default_ext}".replace(":", "_"))
        yield o, target, env
