"""Reports: a video's page and a batch's page are single self-contained HTML files (plots and
thumbnails inline, nothing fetched), with the events marked, the same from JSON Lines or
Parquet, small for long videos and big batches, and `lanetrack report` errors are one line."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
from lanetrack_cli.cli import main

from lanetrack.config import SAMPLE_VIDEO
from lanetrack.outputs.report import batch as batch_report
from lanetrack.outputs.report.plots import envelope, runs
from lanetrack.outputs.report.thumbnails import spread
from lanetrack.outputs.report.video import render, write_video_report
from lanetrack.outputs.telemetry_files import read_telemetry
from tests.support.reports import batch_rows, event_telemetry

EXTERNAL = re.compile(r"""(?:src|href)\s*=\s*["']?(?!data:|#)[a-z]+:""", re.IGNORECASE)


@pytest.fixture(scope="module")
def telemetry(tmp_path_factory):
    return event_telemetry(tmp_path_factory.mktemp("report"))


def test_a_video_page_is_self_contained_with_plots_thumbnails_and_events(telemetry, tmp_path):
    page = write_video_report(telemetry, tmp_path / "run.html", video=SAMPLE_VIDEO)
    text = page.read_text(encoding="utf-8")
    assert text.count("<svg") == 1 and "offset (m)" in text and "departure left" in text and "lane change" in text
    assert text.count("data:image/jpeg;base64,") == 3  # one thumbnail per event
    assert not EXTERNAL.search(text) and "<link" not in text and "<script src" not in text
    for event in ("departure warning left: line in 0.8 s", "lane change right", "lane lost: search restarted"):
        assert event in text
    assert ">7.5 %</b>no lane<" in text  # 3 of 40 frames
    # the same bytes again, and the same page from the Parquet telemetry
    records = read_telemetry(telemetry)
    again = render(records, title="run")
    assert render(records, title="run") == again == render(read_telemetry(telemetry.with_suffix(".parquet")), title="run")


def test_without_a_video_there_are_no_thumbnails(telemetry, tmp_path):
    text = write_video_report(telemetry, tmp_path / "run.html").read_text(encoding="utf-8")
    assert "data:image" not in text and "no annotated video" in text


def test_a_long_video_makes_a_small_page(tmp_path):
    count = 30_000  # 20 minutes at 25 FPS, its source changing every frame
    rng = np.random.default_rng(0)
    records = [{"frame": i, "time_s": i / 25, "source": "look_ahead" if i % 2 else "predicted", "offset_m": float(o),
                "lane_width_m": 3.7, "curvature_1pm": 1e-4, "confidence": 0.9, "departure": None, "events": []}
               for i, o in enumerate(rng.normal(0, 0.3, count))]
    records[12_345]["offset_m"] = 5.0  # an extreme the envelope must keep
    text = render(records, title="long")
    assert len(text) < 1_500_000


def test_envelope_keeps_the_extremes_and_the_gaps():
    values = np.sin(np.linspace(0, 20, 100_000))
    values[50_000], values[60_000:70_000] = 3.0, np.nan
    times, kept = envelope(np.arange(len(values)) / 25, values, max_points=1000)
    assert len(kept) <= 1000 and np.nanmax(kept) == 3.0 and np.isnan(kept).sum() >= 100
    assert envelope(np.arange(5.0), np.ones(5))[1].tolist() == [1.0] * 5


def test_runs_and_spread():
    assert [(r.start, r.stop, r.label) for r in runs(["a", "a", None, "b", "b", "b"])] == [(0, 2, "a"), (3, 6, "b")]
    assert runs([]) == []
    assert spread([5, 1, 1, 3]) == [1, 3, 5]
    assert spread(range(100), 4) == [0, 33, 66, 99]


def test_a_batch_page_of_a_hundred_videos_is_small_sorted_and_linked(tmp_path):
    rows = batch_rows(tmp_path, 100)
    page = batch_report.write_batch_report(tmp_path, rows, {"preset": "udacity", "fps": 250.0})
    text = page.read_text(encoding="utf-8")
    assert page == tmp_path / "report.html" and len(text.encode()) < 5_000_000
    assert text.count("<tr") == 101 and text.count('class="failed"') == 10
    assert text.count('<a href="car') == 90 and 'href="car1/drive001.report.html"' in text
    assert "moov atom not found" in text and 'title="lanes measured on 40% of the frames"' in text
    assert text.count("<svg") == 1 and not EXTERNAL.search(text)
    assert 'data-sort="0.2"' in text  # |offset| p95 of drive000 sorts by its number


def test_report_command_writes_beside_the_telemetry_and_errors_are_one_line(telemetry, tmp_path, capsys):
    assert main(["report", str(telemetry)]) == 0
    assert telemetry.with_name("run.report.html").is_file()
    assert "wrote" in capsys.readouterr().out
    (tmp_path / "bad.jsonl").write_text('{"x": 1}\n')
    for argv, message in ((["report", str(tmp_path / "nope.jsonl")], "telemetry not found"),
                          (["report", str(tmp_path / "bad.jsonl")], "record 1 is not lanetrack telemetry"),
                          (["report", str(SAMPLE_VIDEO)], "not telemetry (not text)"),
                          (["report", str(telemetry), "--video", str(tmp_path / "no.mp4")], "video not found")):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


def test_the_report_command_does_not_import_the_tracker(telemetry, tmp_path):
    # the command line builds the named command's parser alone: the tracker's filterpy and
    # SciPy took seconds of a report's start-up on a loaded machine
    code = ("import sys; from lanetrack_cli.cli import main; "
            f"main(['report', {str(telemetry)!r}, '-o', {str(tmp_path / 'page.html')!r}]); "
            "print(sorted({'filterpy', 'scipy', 'lanetrack.engine.session'} & set(sys.modules)))")
    ran = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert ran.stdout.splitlines()[-1] == "[]" and (tmp_path / "page.html").is_file()
