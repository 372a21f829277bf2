"""Telemetry as Parquet: typed columns, the same values as the JSON Lines of the same run, the
temp-then-rename and interruption behaviour of every output, and the format by extension."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from lanetrack_cli.cli import main

from lanetrack.config import SAMPLE_TRUTH, SAMPLE_VIDEO
from lanetrack.engine.session import track
from lanetrack.frame import RECORD_FIELDS
from lanetrack.io.files import OutputExistsError
from lanetrack.outputs import parquet
from lanetrack.outputs.parquet import ParquetTelemetryWriter, read_parquet, records_table, write_batch_dataset
from lanetrack.outputs.sinks import TelemetrySink
from lanetrack.outputs.telemetry import read_records
from lanetrack.outputs.telemetry_files import read_telemetry

FRAMES = 12


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """One run of the embedded sample written as JSON Lines and as Parquet by the telemetry sink."""
    folder = tmp_path_factory.mktemp("telemetry")
    sinks = [TelemetrySink(folder / "t.jsonl"), TelemetrySink(folder / "t.parquet")]
    for sink in sinks:
        sink.open()
    for result in track(SAMPLE_VIDEO, frames=FRAMES):
        for sink in sinks:
            sink.write(result)
    for sink in sinks:
        sink.close()
    return folder / "t.jsonl", folder / "t.parquet"


def test_parquet_has_typed_columns_and_the_values_of_the_jsonl(both):
    jsonl, parquet_file = both
    assert parquet_file.read_bytes()[:4] == b"PAR1"  # not JSON Lines under a .parquet name
    table = pq.read_table(parquet_file)
    assert tuple(table.column_names) == RECORD_FIELDS
    types = {field.name: field.type for field in table.schema}
    assert types["frame"] == pa.int64() and types["detected"] == pa.bool_() and types["source"] == pa.string()
    assert types["offset_m"] == pa.float64() and types["lane_index"] == pa.int32()
    assert types["events"] == pa.list_(pa.string()) and types["rows"] == pa.list_(pa.int32())
    assert types["left_x"] == pa.list_(pa.float64())
    assert pa.types.is_struct(types["timings_ms"]) and types["timings_ms"].field("warp").type == pa.float64()
    assert table.num_rows == FRAMES
    assert read_parquet(parquet_file) == read_records(jsonl) == read_telemetry(parquet_file)


def test_process_picks_parquet_by_the_extension(tmp_path):
    target = tmp_path / "run.parquet"
    assert main(["process", str(SAMPLE_VIDEO), "--no-video", "--frames", "3", "--quiet", "--telemetry", str(target)]) == 0
    assert pq.read_table(target).column("frame").to_pylist() == [0, 1, 2]


def test_eval_scores_parquet_telemetry(tmp_path, capsys):
    target = tmp_path / "run.parquet"
    assert main(["process", "--no-video", "--frames", "5", "--quiet", "--telemetry", str(target)]) == 0
    assert main(["eval", "--truth", str(SAMPLE_TRUTH), "--telemetry", str(target), "--common-frames"]) == 0
    assert "frames                      5" in capsys.readouterr().out


def _record(frame: int) -> dict:
    return {"frame": frame, "time_s": frame / 25, "detected": True, "source": "look_ahead", "offset_m": 0.1 * frame,
            "confidence": 0.9, "lane_index": 0, "departure": "left" if frame % 2 else None, "events": [],
            "timings_ms": {"warp": 1.0}, "rows": [1, 2], "left_x": [3.0, None], "right_x": [None, 4.5]}


def test_an_interrupted_run_keeps_a_readable_partial_file_and_a_failed_one_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(parquet, "ROW_GROUP_FRAMES", 2)  # several row groups, the last one part full
    target = tmp_path / "t.parquet"
    with pytest.raises(KeyboardInterrupt):
        with ParquetTelemetryWriter(target) as writer:
            for frame in range(5):
                writer.write(_record(frame))
            raise KeyboardInterrupt
    assert not target.exists()
    partial = tmp_path / "t.partial.parquet"
    assert [r["frame"] for r in read_parquet(partial)] == [0, 1, 2, 3, 4]
    assert pq.ParquetFile(partial).num_row_groups == 3
    with pytest.raises(ValueError):
        with ParquetTelemetryWriter(target) as writer:
            writer.write(_record(0))
            raise ValueError("a bad frame")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.partial.parquet"]  # no temporary, no lock left
    with ParquetTelemetryWriter(target) as writer:
        writer.write(_record(0))
    assert read_parquet(target)[0]["left_x"] == [3.0, None]
    with pytest.raises(OutputExistsError):
        ParquetTelemetryWriter(target)


def test_not_parquet_is_one_clear_error(tmp_path):
    fake = tmp_path / "fake.parquet"
    fake.write_text('{"frame": 0}\n')
    with pytest.raises(ValueError, match="fake.parquet: not a Parquet file"):
        read_telemetry(fake)
    pq.write_table(pa.table({"x": [1]}), tmp_path / "other.parquet")
    with pytest.raises(ValueError, match="not lanetrack telemetry"):
        read_telemetry(tmp_path / "other.parquet")


def test_a_batch_dataset_is_queried_with_duckdb(tmp_path):
    duckdb = pytest.importorskip("duckdb")
    for name, frames in (("car1/front", 6), ("car2/front", 3)):
        path = tmp_path / f"{name}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        with ParquetTelemetryWriter(path) as writer:
            for frame in range(frames):
                writer.write(_record(frame))
    dataset = write_batch_dataset(tmp_path / "telemetry.parquet", [
        (name, read_parquet(tmp_path / f"{name}.parquet")) for name in ("car1/front", "car2/front")])
    assert dataset == tmp_path / "telemetry.parquet"
    warned = duckdb.sql(f"SELECT video, count(*) AS frames FROM '{dataset}' WHERE departure IS NOT NULL"
                        " GROUP BY video ORDER BY video").fetchall()
    assert warned == [("car1/front", 3), ("car2/front", 1)]
    assert duckdb.sql(f"SELECT max(timings_ms.warp), sum(len(rows)) FROM '{dataset}'").fetchall() == [(1.0, 18)]
    assert records_table([_record(0)], video="v").column_names[0] == "video"
