"""The reports in a real headless browser (chromium; skipped without it): the pages load with no
console message at all, draw something, and the batch table sorts when a header is clicked; and
a batch writes its Parquet dataset, its page and one page per video, linked."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from lanetrack.config import SAMPLE_VIDEO
from lanetrack.outputs.report import batch as batch_report
from lanetrack.outputs.report.video import write_video_report
from lanetrack.outputs.telemetry import read_records
from tests.support.browser import load
from tests.support.paths import PROJECT_ROOT, TEST_DATA_DIR
from tests.support.readme import python_examples
from tests.support.reports import batch_rows, event_telemetry

pytestmark = pytest.mark.slow  # starts a browser or a batch's worker processes


@pytest.fixture(scope="module")
def telemetry(tmp_path_factory):
    return event_telemetry(tmp_path_factory.mktemp("report"))


def _drawn(image) -> float:
    """The share of pixels that are not the page's white."""
    return float((image.min(axis=2) < 235).mean())


def test_the_browser_tells_a_console_error():
    # the check the other tests rely on: a page with a script error is caught
    page = TEST_DATA_DIR / "console_error.html"
    assert any("Uncaught ReferenceError" in line for line in load(page, screenshot=False).console)


def test_a_video_page_loads_without_errors_and_draws(telemetry, tmp_path):
    page = write_video_report(telemetry, tmp_path / "run.html", video=SAMPLE_VIDEO)
    loaded = load(page)
    assert loaded.console == []
    assert loaded.screenshot is not None and 0.05 < _drawn(loaded.screenshot) < 0.9


def test_a_batch_page_loads_without_errors_and_sorts(tmp_path):
    page = batch_report.write_batch_report(tmp_path, batch_rows(tmp_path, 30), {"preset": "udacity"})
    loaded = load(page)
    assert loaded.console == []
    assert loaded.screenshot is not None and 0.05 < _drawn(loaded.screenshot) < 0.9
    # click "|offset| p95 (m)" twice (descending), then read the first column's order back
    probe = tmp_path / "probe.html"
    probe.write_text(page.read_text(encoding="utf-8").replace("</body>", """<script>
var head = Array.prototype.find.call(document.querySelectorAll("th"), function (h) { return h.textContent.indexOf("p95") >= 0; });
head.click(); head.click();
document.body.setAttribute("data-order", Array.prototype.map.call(document.querySelector("tbody").rows,
  function (row) { return row.cells[0].textContent; }).join(","));
</script></body>"""), encoding="utf-8")
    dom = load(probe, dump_dom=True).dom
    order = dom.split('data-order="', 1)[1].split('"', 1)[0].split(",")
    assert order[0] == "car1/drive029" and order[-1].startswith("car")  # the largest p95 first
    failed = [name for name in order if name.endswith(("03", "13", "23"))]
    assert order[-len(failed):] == failed  # videos without a value sort last


def test_a_batch_writes_its_dataset_and_pages(tmp_path):
    duckdb = pytest.importorskip("duckdb")
    inputs = tmp_path / "in"
    for name in ("car1/front.mp4", "car2/front.mp4"):
        (inputs / name).parent.mkdir(parents=True)
        (inputs / name).symlink_to(SAMPLE_VIDEO)
    (inputs / "bad.mp4").write_bytes(b"not a video")
    outdir = tmp_path / "out" / "drives"  # where the README's query looks
    result = subprocess.run([sys.executable, "-m", "lanetrack_cli", "batch", str(inputs), "-o", str(outdir),
                             "--workers", "2", "--frames", "20", "--quiet"],
                            cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 1, result.stderr  # the bad video failed
    assert f"{outdir / 'telemetry.parquet'}, {outdir / 'report.html'}" in result.stdout
    per_video = duckdb.sql(f"SELECT video, count(*), count(departure) FROM '{outdir / 'telemetry.parquet'}'"
                           " GROUP BY video ORDER BY video").fetchall()
    assert per_video == [(name, 20, sum(r["departure"] is not None for r in read_records(outdir / f"{name}.jsonl")))
                         for name in ("car1/front", "car2/front")]
    [query] = python_examples(PROJECT_ROOT / "README.md", "## What comes out")  # the README's, as written
    shown = subprocess.run([sys.executable, "-c", query], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                           check=True).stdout
    assert "car1/front" in shown and "car2/front" in shown and "warned" in shown
    page = (outdir / "report.html").read_text(encoding="utf-8")
    assert 'href="car1/front.report.html"' in page and "bad" in page
    video_page = (outdir / "car1" / "front.report.html").read_text(encoding="utf-8")
    assert "front_lanes.mp4" in video_page and video_page.count("data:image/jpeg") == 0  # no events in 20 frames
    rows = json.loads((outdir / "summary.json").read_text())["videos"]
    assert sorted(row["status"] for row in rows) == ["done", "done", "failed"]
    assert load(outdir / "report.html", screenshot=False).console == []
