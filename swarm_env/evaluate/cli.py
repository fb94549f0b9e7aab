"""``evaluate.py``'s main: validate, run the episodes (here or on Ray), write and compare the results.

Exit status (also in ``--help`` and the package docstring): 0 ok, 1 a
regression against ``--baseline``, 2 a usage or input error (one line on
stderr), 3 a user's own code (``--policy``/``--scenario module:Class``)
raised or returned bad actions (the user's frames of the traceback shown,
once), 130 interrupted (Ctrl-C; one line with the ``--resume`` hint).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import Any

from . import _util
from ._util import InputError, UserCodeError, record_key, user_traceback
from .episodes import episode_key, evaluate
from .media import plot_coverage, plot_formation, write_replays, write_videos
from .options import (
    build_parser,
    output_paths,
    policies_from_args,
    print_lists,
    scenarios_from_args,
    validate,
)
from .outputs import OutputLocks, json_text, write_atomic
from .report import compare_to_baseline, load_baseline, results_table
from .specs import takes_model
from .sweep import (
    PART_SUFFIX,
    PartFile,
    check_models,
    model_digest,
    read_previous,
    run_parallel,
    sweep_settings,
)

__all__ = ["main"]

PROG = "evaluate.py"
_NOTHING_KEPT = "; nothing was kept (with --json PATH, finished episodes are kept for --resume)"


class _Progress:
    """What a failed or interrupted run tells its user: where its finished episodes are."""

    def __init__(self) -> None:
        self.part: str | None = None
        self.kept = 0
        self.earlier = 0  # of those, the records --resume read from --json PATH itself

    def hint(self) -> str:
        if self.part is None or self.kept == 0:
            return ""
        where = self.part
        if self.earlier:
            where = f"{self.part.removesuffix('.part')} and {self.part}"
        return (f"; the {self.kept} finished episode(s) are kept in {where}: "
                "run the same command with --resume to go on")


def _run(args: argparse.Namespace, progress: _Progress) -> int:
    if print_lists(args):
        return _util.EXIT_OK
    validate(args)
    with OutputLocks(output_paths(args)):
        return _run_locked(args, progress)


def _run_locked(args: argparse.Namespace, progress: _Progress) -> int:
    baseline, baseline_sweep = load_baseline(args.baseline) if args.baseline else (None, None)
    scenarios = scenarios_from_args(args)
    policies = policies_from_args(args)
    seeds = list(range(args.seed, args.seed + args.episodes))
    if args.video:
        from swarm_env.video import check_video_options

        try:  # before the episodes: a bad --video would otherwise fail only after them
            check_video_options(args.video, args.video_fps, args.video_duration)
        except (ValueError, ImportError) as exc:
            raise InputError(f"--video: {exc}") from None
    many = len(policies) * len(scenarios) > 1
    sweep = {s.name: sweep_settings(s) for s in scenarios}
    done, old_sweep = read_previous(args.json, sweep) if args.resume else ({}, {})
    part = PartFile(args.json + PART_SUFFIX, sweep, args.resume) if args.json else None
    keys = [episode_key(p, s.name, seed) for p in policies for s in scenarios for seed in seeds]
    if part is not None:
        progress.part = part.path
        progress.kept = progress.earlier = len(done)

    models = {name: args.model if takes_model(name) else None for name in policies}
    digests = {name: model_digest(path) for name, path in models.items() if path}
    if args.resume:
        check_models(args.json, done, digests)

    def keep(record: dict) -> None:
        if record["policy"] in digests:  # the model file is part of the config, as the mesh is
            record["model_sha256"] = digests[record["policy"]]
        if part is not None:
            part.write(record)
            progress.kept += 1

    try:
        if args.workers > 1:
            runs = [(p, models[p], s, seed) for p in policies for s in scenarios for seed in seeds
                    if episode_key(p, s.name, seed) not in done]
            fresh = run_parallel(runs, args.workers, address=args.ray_address,
                                 show_progress=not args.no_progress,
                                 on_record=keep)
            outcomes = []
        else:
            outcomes = evaluate(policies, scenarios, seeds, plot_groups=args.plot is not None,
                                positions_every=10 if many else 1, show_progress=not args.no_progress,
                                replay=args.replay is not None or args.video is not None, skip=done,
                                on_outcome=lambda o: keep(o.record))
            fresh = [o.record for o in outcomes]
    finally:
        if part is not None:
            # Kept for --resume until the JSON is written, unless it holds no record at all.
            part.close(remove=progress.kept == 0)
            if progress.kept == 0:
                progress.part = None
    by_key = {**done, **{record_key(r): r for r in fresh}}
    # This sweep's records in its (policy, scenario, seed) order, then those of
    # an earlier sweep into the same file that this one did not ask for.
    wanted = set(keys)
    records = [by_key[k] for k in keys] + [r for k, r in done.items() if k not in wanted]
    if args.json:
        # First of all outputs: whatever fails after this, the records are on disk.
        write_atomic(args.json, json_text({
            "results": records, "argv": sys.argv[1:] if args.argv is None else args.argv,
            "sweep": {**old_sweep, **sweep}}))
        if os.path.exists(part.path):
            os.unlink(part.path)
        progress.part = None
    table = results_table(records)
    print(table)
    if args.json:
        print(f"wrote {args.json}")
    if args.markdown:
        write_atomic(args.markdown, table + "\n")
        print(f"wrote {args.markdown}")
    if args.plot:
        firsts = [o for o in outcomes if o.recorder.record_positions]
        print(f"wrote {plot_formation(firsts, args.plot)}")
        if many:
            stem, ext = os.path.splitext(args.plot)
            print(f"wrote {plot_coverage(outcomes, stem + '-coverage' + (ext or '.png'))}")
    if args.replay:
        for written in write_replays(outcomes, args.replay):
            print(f"wrote {written} ({os.path.getsize(written) / 1e6:.2f} MB)")
    if args.video:
        for written in write_videos(outcomes, args.video, args.video_fps, args.video_duration):
            print(f"wrote {written} ({os.path.getsize(written) / 1e6:.2f} MB)")
    if baseline is not None:
        other: list[str] = []
        lines, matched = compare_to_baseline(records, baseline, args.tolerance, settings=sweep,
                                             baseline_settings=baseline_sweep, other_config=other)
        for line in other:
            print(f"{PROG}: note: not compared with the baseline, run with another config: {line}",
                  file=sys.stderr)
        if matched == 0:
            why = f" (same scenario/policy/seed, another config: {other[0]})" if other else ""
            raise InputError(f"no record of this run matches the baseline {args.baseline!r} "
                             f"by scenario/policy/seed and config{why}")
        if lines:
            print(f"REGRESSION against {args.baseline} ({len(lines)} metric(s)):", file=sys.stderr)
            for line in lines:
                print("  " + line, file=sys.stderr)
            return _util.EXIT_REGRESSION
        print(f"baseline {args.baseline}: {matched} record(s) matched, no regression")
    return _util.EXIT_OK


def _user_error(message: str, brief: str, progress: _Progress) -> int:
    print(f"{PROG}: error: {message}{progress.hint()}", file=sys.stderr)
    if brief:
        print(brief, file=sys.stderr)
    return _util.EXIT_USER_CODE


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (``sys.argv[1:]`` when None).

    Returns
    -------
    int
        0 ok, 1 a regression against ``--baseline``, 2 a usage or input error,
        3 a user's policy or scenario code raised (or returned bad actions),
        130 interrupted.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = None if argv is None else list(argv)
    progress = _Progress()
    try:
        return _run(args, progress)
    except InputError as exc:
        print(f"{PROG}: error: {exc}{progress.hint()}", file=sys.stderr)
        return _util.EXIT_INPUT
    except UserCodeError as exc:
        return _user_error(str(exc), exc.brief, progress)
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted{progress.hint() or _NOTHING_KEPT}", file=sys.stderr)
        return _util.EXIT_INTERRUPTED
    except BaseException as exc:  # (SystemExit or a BaseException of a user's own too)
        brief = user_traceback(exc)
        if brief is None:
            raise  # this package's own bug: the whole traceback
        return _user_error(f"user code raised {type(exc).__name__}: {_one_line(exc)}", brief, progress)


def _one_line(exc: Any) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__
