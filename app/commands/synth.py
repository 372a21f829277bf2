"""`lanetrack synth`: render a synthetic dashcam clip and its ground truth."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pydantic import ValidationError

from lanetrack.io.files import check_distinct, check_target, write_text_output
from lanetrack.synth.renderer import render_clip
from lanetrack.synth.rig import CAMERAS, PRESET_CAMERA
from lanetrack.synth.scenarios import LANE_CHANGE_VARIANTS, SAMPLE_SCENARIO, SCENARIOS, scenario
from lanetrack.text import counted

from ..errors import UserError
from .common import add_config_options, config_from_args


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    return width, height


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("synth", help="render a synthetic road clip with exact ground truth")
    parser.add_argument("scenario", nargs="?", default=SAMPLE_SCENARIO, choices=[*sorted(SCENARIOS), LANE_CHANGE_VARIANTS],
                        help=f"named scene with a fixed seed (default: {SAMPLE_SCENARIO}, the embedded sample's);"
                             f" {LANE_CHANGE_VARIANTS}: a lane-change scene drawn from --seed (timing,"
                             " direction, one or two changes, lane width, speed, curves)")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="MP4 to write (default: out/<scenario>.mp4); truth goes to <name>.truth.jsonl")
    parser.add_argument("--truth", type=Path, default=None, help="ground-truth JSONL (default: next to the MP4)")
    parser.add_argument("--duration", type=float, default=None, help="seconds")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--size", type=_size, default=None, metavar="WxH", help="e.g. 640x360")
    parser.add_argument("--fps", type=float, default=None)
    parser.add_argument("--curvature-scale", type=float, default=None, help="multiplies every curvature")
    parser.add_argument("--lane-width", type=float, default=None, help="meters between line centers")
    cameras = "; ".join(f"{name}: {camera.description}" for name, camera in CAMERAS.items())
    parser.add_argument("--camera", choices=[PRESET_CAMERA, *CAMERAS], default=PRESET_CAMERA,
                        help=f"{PRESET_CAMERA} (default): the config's camera at the mount its perspective"
                             f" preset implies; {cameras}. A named camera's calibration is written"
                             " to <name>.camera.json beside the MP4")
    add_config_options(parser)
    parser.add_argument("--overwrite", action="store_true", help="replace existing output files")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    options = {"duration_s": args.duration, "seed": args.seed, "size": args.size, "fps": args.fps,
               "curvature_scale": args.curvature_scale, "lane_width_m": args.lane_width}
    try:
        scene = scenario(args.scenario, **{k: v for k, v in options.items() if v is not None})
    except ValidationError as exc:
        first = exc.errors()[0]
        raise UserError(f"{'.'.join(map(str, first['loc']))}: {first['msg']}") from None
    config = config_from_args(args)
    video = args.output or config.output.directory / f"{args.scenario}.mp4"
    truth = args.truth or video.with_name(f"{video.stem}.truth.jsonl")
    calibration = None if args.camera == PRESET_CAMERA else video.with_name(f"{video.stem}.camera.json")
    check_distinct({"-o": video, "--truth": truth, "the calibration": calibration}, {})
    if calibration is not None:
        check_target(calibration, args.overwrite)  # refused before the render, not after it
    summary = render_clip(scene, config, video, truth, overwrite=args.overwrite, camera=args.camera)
    if calibration is not None:
        lens = json.dumps(CAMERAS[args.camera].model().to_dict(), indent=2) + "\n"
        write_text_output(calibration, lens, overwrite=args.overwrite)
    rate = summary.frames / scene.fps / summary.seconds
    written = ", ".join(str(p) for p in (summary.video, summary.truth, calibration) if p is not None)
    print(f"wrote {written}: {counted(summary.frames, 'frame')} in {summary.seconds:.1f} s ({rate:.2f}x real time)")
    return 0
