"""``evaluate.py``'s main: validate, run the episodes (here or on Ray), write and compare the results."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

from ._util import InputError, ensure_dir, record_key
from .episodes import episode_key, evaluate
from .media import plot_coverage, plot_formation, write_replays, write_videos
from .options import build_parser, policies_from_args, scenarios_from_args, validate
from .report import compare_to_baseline, load_results, results_table
from .specs import takes_model
from .sweep import PART_SUFFIX, PartFile, read_previous, run_parallel, sweep_settings

__all__ = ["main"]


def _run(args: argparse.Namespace) -> int:
    validate(args)
    baseline = load_results(args.baseline) if args.baseline else None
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
    sweep = {s.name: sweep_settings(s.config) for s in scenarios}
    done, old_sweep = read_previous(args.json, sweep) if args.resume else ({}, {})
    part = PartFile(args.json + PART_SUFFIX, sweep, args.resume) if args.json else None
    keys = [episode_key(p, s.name, seed) for p in policies for s in scenarios for seed in seeds]
    try:
        if args.workers > 1:
            models = {name: args.model if takes_model(name) else None for name in policies}
            runs = [(p, models[p], s, seed) for p in policies for s in scenarios for seed in seeds
                    if episode_key(p, s.name, seed) not in done]
            fresh = run_parallel(runs, args.workers, address=args.ray_address,
                                 show_progress=not args.no_progress,
                                 on_record=part.write if part is not None else None)
            outcomes = []
        else:
            outcomes = evaluate(policies, scenarios, seeds, plot_groups=args.plot is not None,
                                positions_every=10 if many else 1, show_progress=not args.no_progress,
                                replay=args.replay is not None or args.video is not None, skip=done,
                                on_outcome=(lambda o: part.write(o.record)) if part is not None else None)
            fresh = [o.record for o in outcomes]
    except BaseException:
        if part is not None:
            part.close(remove=False)  # kept for --resume
        raise
    by_key = {**done, **{record_key(r): r for r in fresh}}
    # This sweep's records in its (policy, scenario, seed) order, then those of
    # an earlier sweep into the same file that this one did not ask for.
    wanted = set(keys)
    records = [by_key[k] for k in keys] + [r for k, r in done.items() if k not in wanted]
    table = results_table(records)
    print(table)
    if args.json:
        ensure_dir(args.json)
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"results": records, "argv": sys.argv[1:] if args.argv is None else args.argv,
                       "sweep": {**old_sweep, **sweep}},
                      fh, indent=1, allow_nan=False)
            fh.write("\n")
        part.close(remove=True)
        print(f"wrote {args.json}")
    if args.markdown:
        ensure_dir(args.markdown)
        with open(args.markdown, "w", encoding="utf-8") as fh:
            fh.write(table + "\n")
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
        lines, matched = compare_to_baseline(records, baseline, args.tolerance)
        if matched == 0:
            raise InputError(f"no record of this run matches the baseline {args.baseline!r} "
                             "by scenario/policy/seed")
        if lines:
            print(f"REGRESSION against {args.baseline} ({len(lines)} metric(s)):", file=sys.stderr)
            for line in lines:
                print("  " + line, file=sys.stderr)
            return 1
        print(f"baseline {args.baseline}: {matched} record(s) matched, no regression")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 1 regression, 2 input error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = None if argv is None else list(argv)
    try:
        return _run(args)
    except InputError as exc:
        print(f"evaluate.py: error: {exc}", file=sys.stderr)
        return 2
