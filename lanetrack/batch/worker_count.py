"""How many videos a batch runs at a time by default: the usable cores over the cores one worker
keeps busy, decoder and encoder included.

A worker is more than one core: its ffmpeg decoder (and encoder, with the annotated MP4) and its
reader and writer threads run beside the tracker's thread, so one worker per core oversubscribes
the machine, and on two cores two workers were measured slower than one. WORKER_CORES is what
`python -m lanetrack.batch.worker_count CLIP` measures on one video: the worker's CPU (every thread,
its ffmpeg processes) over the CPU of the thread that runs the tracker, whose frames everything
else waits for. A ratio of CPU times, so it reads the same on a loaded machine, where CPU over
wall time reads the share the worker was given. Figures and machine in docs/performance.md.
"""

from __future__ import annotations

import argparse
import tempfile
import time

from lanetrack.engine.runner import usable_cores

# measured as the docstring says on the shared 1280x720 clip (docs/performance.md)
WORKER_CORES_TELEMETRY = 2.0  # --no-video: the decoder and its reader beside the tracker
WORKER_CORES_VIDEO = 4.5  # with the annotated MP4: the x264 encoder's threads too


def default_workers(video: bool, cores: int | None = None) -> int:
    """The workers that keep `cores` (default: the usable cores) busy without their decoders and
    encoders queueing for them: the nearest whole number of workers, at least one."""
    worker_cores = WORKER_CORES_VIDEO if video else WORKER_CORES_TELEMETRY
    return max(1, round((cores if cores is not None else usable_cores()) / worker_cores))


def measure_worker_cores(path: str, video: bool, frames: int | None = None) -> float:
    """The cores one batch worker keeps busy on the video at `path` (its first `frames`; see the
    module docstring)."""
    from lanetrack.batch.inputs import expand_inputs
    from lanetrack.batch.task import one_core, plan_jobs, run_task
    from lanetrack.config import load_config

    one_core()
    with tempfile.TemporaryDirectory() as outdir:
        [job] = plan_jobs(expand_inputs([path]), outdir, load_config(), video=video, frames=frames)
        tracker_started_s = time.thread_time()  # run_task runs the tracker on this thread
        summary = run_task(job)
        tracker_s = time.thread_time() - tracker_started_s
    if summary["status"] != "done":
        raise SystemExit(f"cannot measure on {path}: {summary['error']}")
    return summary["cpu_s"] / tracker_s


def main() -> None:
    parser = argparse.ArgumentParser(description="measure the cores one batch worker keeps busy on a video")
    parser.add_argument("video", help="a video the default preset fits (the shared 1280x720 clip)")
    args = parser.parse_args()
    for video in (False, True):
        print(f"{'with the annotated MP4' if video else 'telemetry only'}: {measure_worker_cores(args.video, video):.2f}"
              " cores a worker")


if __name__ == "__main__":
    main()
