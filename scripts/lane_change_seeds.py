"""Lane changes over seeded `lane_change_varied` scenes: per seed and in total, changes reported
once of the truth's, spurious ones and TuSimple accuracy (rendered and tracked in-process).

    python scripts/lane_change_seeds.py --seeds 0-19 [--size 640x360] [--config udacity.toml] [--set KEY=VALUE]
"""

from __future__ import annotations

import argparse

from lanetrack.config import CONFIG_DIR, load_config
from lanetrack.synth.scenarios import LANE_CHANGE_VARIANTS, scenario
from lanetrack.tools.evaluate import evaluate
from lanetrack.tools.rendered import render_and_track


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-19", help="FIRST-LAST")
    parser.add_argument("--size", default="640x360", help="WxH")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    parser.add_argument("--config", default="udacity.toml", help="a file in the config directory")
    args = parser.parse_args()
    first, last = (int(v) for v in args.seeds.split("-"))
    width, height = (int(v) for v in args.size.split("x"))
    config = load_config(CONFIG_DIR / args.config, args.set)
    totals = {"truth": 0, "reported": 0, "spurious": 0}
    accuracies = []
    for seed in range(first, last + 1):
        scene = scenario(LANE_CHANGE_VARIANTS, seed=seed, size=(width, height))
        truth, telemetry = render_and_track(scene, config)
        report = evaluate(truth, telemetry)
        changes = report.lane_changes
        assert changes is not None
        for key in totals:
            totals[key] += getattr(changes, key)
        accuracies.append(report.tusimple_accuracy or 0.0)
        events = [(r["frame"], e) for r in telemetry for e in r["events"] if e.startswith("lane change")]
        crossings = [i for i in range(1, len(truth)) if truth[i]["lane_index"] != truth[i - 1]["lane_index"]]
        print(f"seed {seed:3d}: {changes.reported}/{changes.truth} reported, {changes.spurious} spurious,"
              f" accuracy {100 * (report.tusimple_accuracy or 0):.1f} %, crossings {crossings}, events {events}",
              flush=True)
    print(f"total: {totals['reported']}/{totals['truth']} reported, {totals['spurious']} spurious, mean accuracy"
          f" {100 * sum(accuracies) / len(accuracies):.1f} %, min {100 * min(accuracies):.1f} %")


if __name__ == "__main__":
    main()
