"""`lanetrack batch`: many videos, on a local process pool or on Ray, into one output folder."""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from collections.abc import Callable, Generator
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from tqdm import tqdm

from lanetrack.batch.inputs import expand_inputs
from lanetrack.batch.outputs import write_batch_outputs
from lanetrack.batch.pool import run_pool
from lanetrack.batch.ray_runner import LOCAL, RayLost, RaySetupError, check_address, import_ray, run_ray
from lanetrack.batch.summary import claim_batch, run_figures, write_batch_summary
from lanetrack.batch.task import BatchJob, FramesDone, RunnerEvent, failed_summary, finished_summary, plan_jobs
from lanetrack.batch.worker_count import default_workers
from lanetrack.io.signals import describe, exit_status
from lanetrack.io.video import VideoError, probe
from lanetrack.text import counted

from .common import add_config_options, config_from_args, positive_int

PROBE_THREADS = 8  # ffmpeg probes at once while counting the batch's frames (they wait on I/O)
EXIT_FAILED = 1  # a video failed


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "batch", help="many videos: telemetry, summaries and annotated MP4s, on all cores or on Ray",
        description="Process many videos into OUTDIR: per video the annotated MP4, the telemetry JSONL and"
                    " a summary JSON (relative paths kept), and summary.json + summary.csv for the batch.",
    )
    parser.add_argument("inputs", nargs="+", metavar="INPUT",
                        help="video file, folder (searched recursively), glob pattern (quoted) or @list.txt")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUTDIR", help="output folder")
    add_config_options(parser)
    parser.add_argument("--workers", type=positive_int, default=None, metavar="N",
                        help="videos at a time (default: as many as the usable cores keep busy, a worker's"
                             " decoder and encoder counted; with --ray ADDRESS: as many as the cluster runs)")
    parser.add_argument("--ray", nargs="?", const=LOCAL, default=None, metavar="ADDRESS",
                        help="run the videos as Ray tasks: on a local Ray instance, or on the cluster at"
                             " ADDRESS ('auto', 'ray://HOST:10001'); needs pip install 'lanetrack[ray]'")
    parser.add_argument("--no-video", action="store_true", help="telemetry and summaries only, no annotated MP4")
    again = parser.add_mutually_exclusive_group()
    again.add_argument("--resume", dest="force", action="store_false", default=False,
                       help="skip videos whose outputs are complete, redo the rest (default)")
    again.add_argument("--force", dest="force", action="store_true", help="redo every video")
    parser.add_argument("--frames", type=positive_int, default=None, metavar="N",
                        help="only the first N frames of each video")
    parser.add_argument("--quiet", action="store_true", help="no progress bar or per-video lines")
    parser.set_defaults(run=run)


def _expected_frames(jobs: list[BatchJob], limit: int | None) -> list[int]:
    """Each video's frame count from its container (0 when it cannot be read: its task says why)."""

    def count(job: BatchJob) -> int:
        try:
            frames = probe(job.input).frame_count or 0
        except VideoError:
            return 0
        return frames if limit is None else min(frames, limit)

    with ThreadPoolExecutor(PROBE_THREADS) as pool:
        return list(pool.map(count, jobs))


def _line(row: dict[str, Any]) -> str:
    if row["status"] == "failed":
        return f"failed  {row['name']}: {row['error']}"
    warning = f"; warning: {row['warning']}" if row.get("warning") else ""
    warning += "".join(f"; warning: {fit}" for fit in row.get("fit_warnings") or ())
    return (f"done    {row['name']}: {counted(row['frames'], 'frame')} ({row['measured_frames']} measured,"
            f" {row['predicted_frames']} predicted, {row['none_frames']} none), {row['fps']:.1f} FPS{warning}")


def _run_jobs(args: argparse.Namespace, jobs: list[BatchJob], workers: int | None,
              say: Callable[[str], None]) -> tuple[dict[int, dict[str, Any]], KeyboardInterrupt | RayLost | None]:
    """Run `jobs` on the chosen runner under one progress bar: their summaries by index, and
    what ended the batch early, if anything did: a stop signal, or Ray lost."""
    expected = _expected_frames(jobs, args.frames)
    # longest first: the last videos to finish are short ones, so no core idles long at the end
    order = sorted(range(len(jobs)), key=lambda i: -expected[i])
    ordered = [jobs[i] for i in order]
    events: Generator[RunnerEvent, None, None] = (
        run_pool(ordered, min(workers or 1, len(jobs))) if args.ray is None else run_ray(ordered, args.ray, workers)
    )
    results: dict[int, dict[str, Any]] = {}
    bar = tqdm(total=sum(expected), unit="frame", desc="batch", disable=args.quiet or None, file=sys.stderr)
    tell = partial(tqdm.write, file=sys.stderr)
    try:
        with bar:
            for event in events:
                if isinstance(event, FramesDone):
                    bar.update(event.count)
                    continue
                index, row = order[event.index], event.summary
                results[index] = row
                bar.total += (row.get("frames") or 0) - expected[index]  # the container's count is an estimate
                bar.refresh()
                # a failure's reason shows with --quiet too: the summary would only count it
                (say if row["status"] != "failed" else tell)(_line(row))
    except (KeyboardInterrupt, RayLost) as stop:  # Ctrl+C, SIGTERM, SIGHUP (lanetrack.io.signals)
        return results, stop
    finally:
        events.close()  # stops the workers (after an interrupt, the running videos keep .partial outputs)
    return results, None


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if args.ray is not None:  # errors: LanetrackError, one line (lanetrack_cli.cli)
        import_ray()
        check_address(args.ray)
    videos = expand_inputs(args.inputs, args.output)
    jobs = plan_jobs(videos, args.output, config, video=not args.no_video, frames=args.frames)
    claim = claim_batch(args.output)
    previous = {} if args.force else {i: s for i, job in enumerate(jobs) if (s := finished_summary(job))}
    todo = [i for i in range(len(jobs)) if i not in previous]
    say = (lambda text: None) if args.quiet else (lambda text: tqdm.write(text, file=sys.stderr))
    if previous:
        say(f"skipping {len(previous)} of {counted(len(jobs), 'video')}: complete in {args.output} (--force redoes them)")
    workers = (args.workers if args.workers is not None or args.ray not in (None, LOCAL)
               else default_workers(video=not args.no_video))
    started_at, started = datetime.now(UTC), time.perf_counter()
    results: dict[int, dict[str, Any]] = {}
    interrupted, lost = None, None
    if todo:
        try:
            done, ended = _run_jobs(args, [jobs[i] for i in todo], workers, say)
        except RaySetupError:
            claim.release()
            raise
        results = {todo[index]: row for index, row in done.items()}
        interrupted, lost = (ended, None) if isinstance(ended, KeyboardInterrupt) else (None, ended)
    wall_s = time.perf_counter() - started
    rows = []
    for index, job in enumerate(jobs):
        if index in results:
            rows.append(results[index])
        elif index in previous:
            rows.append({**previous[index], "status": "skipped"})
        elif (interrupted or lost) and (late := finished_summary(job)) is not None:  # it finished as the batch ended
            rows.append(late)
        elif lost:  # a row for every input, so that the summary says what --resume will redo
            rows.append(failed_summary(job, str(lost)))
    counts = {status: sum(row["status"] == status for row in rows) for status in ("done", "failed", "skipped")}
    figures = run_figures(list(results.values()), wall_s)
    misfits = sum(bool(row.get("fit_warnings")) for row in rows)  # videos the preset may not fit
    batch = {
        "started": started_at.isoformat(timespec="seconds"), "wall_s": round(wall_s, 3),
        "runner": "local" if args.ray is None else f"ray {args.ray}", "workers": workers,
        "videos": len(jobs), **counts, "fit_warnings": misfits, "not_finished": len(jobs) - len(rows),
        "interrupted": interrupted is not None,
        **figures,
        "preset": config.name, "video": not args.no_video,
    }
    json_path, csv_path = write_batch_summary(claim, rows, batch)
    written = [json_path, csv_path, *write_batch_outputs(args.output, rows, batch)]  # telemetry.parquet, report.html
    print(f"{counted(len(jobs), 'video')}: {counts['done']} done, {counts['failed']} failed, {counts['skipped']} skipped"
          + (f", {batch['not_finished']} not finished ({describe(interrupted)}: the same command finishes them)"
             if interrupted is not None else "")
          + (f"; {counted(figures['frames'], 'frame')} in {wall_s:.1f} s ({figures['fps']} FPS)" if figures["frames"] else "")
          + (f"; CPU {figures['cpu_ms_per_frame']} ms a frame, {figures['core_hours_per_video_hour']} core-hours"
             " an hour of video" if figures["cpu_ms_per_frame"] else ""))
    if misfits:
        print(f"lanetrack batch: warning: the preset {config.name!r} may not fit {misfits} of the {counted(len(rows), 'video')}"
              f" (their fit_warnings in {csv_path}): make a preset for a camera from one of its videos with:"
              " lanetrack setup VIDEO -o my_camera.toml", file=sys.stderr)
    print("wrote " + ", ".join(map(str, written)))
    if lost is not None:
        not_done = len(jobs) - counts['done'] - counts['skipped']
        print(f"lanetrack batch: error: {lost}: {not_done} of {counted(len(jobs), 'video')}"
              " not done (the same command finishes them)", file=sys.stderr)
    if interrupted is not None:
        return exit_status(interrupted)
    return EXIT_FAILED if counts["failed"] else 0

