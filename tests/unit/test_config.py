"""Presets by name, `--set` parsing, value checks and the errors that name their source."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from lanetrack_cli.cli import main
from pydantic import BaseModel

from lanetrack.config import (
    CONFIG_DIR,
    ConfigError,
    LanetrackConfig,
    config_to_toml,
    load_config,
    preset_names,
)
from lanetrack.geometry.birdseye import build_birdseye
from lanetrack.geometry.camera import camera_for


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_presets_load_by_name_or_path():
    assert preset_names() == ["p1", "udacity"]
    assert load_config("p1") == load_config(CONFIG_DIR / "p1.toml") == load_config(str(CONFIG_DIR / "p1.toml"))
    assert load_config().name == "udacity" and load_config().camera.calibration == CONFIG_DIR / "udacity_camera.json"
    with pytest.raises(ConfigError, match=r"config not found: p2 \(a TOML file, or a preset: p1, udacity\)"):
        load_config("p2")
    with pytest.raises(ConfigError, match="config not found: p1.toml"):  # a path is a path
        load_config("p1.toml")


def test_a_file_named_like_a_preset_wins(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "p1", 'name = "mine"\n')
    assert load_config("p1").name == "mine"


def test_set_values_parse_as_json_then_toml_then_text(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cam.json").write_text("{}")
    config = load_config("udacity", [
        "search.margin=80",                 # JSON number
        "overlay.hud=false",                # JSON literal
        "perspective.size=[640, 360]",      # JSON array
        "output.preset=fast",               # neither: the text itself
        "threshold.direction=[0.1, 0.8]",
        "name='quoted'",                    # TOML string
        "camera.calibration=cam.json",      # relative to the working folder, not the preset's
    ])
    assert config.search.margin == 80 and config.overlay.hud is False
    assert config.perspective.size == (640, 360) and config.threshold.direction == (0.1, 0.8)
    assert config.output.preset == "fast" and config.name == "quoted"
    assert config.camera.calibration == tmp_path / "cam.json"
    assert load_config("udacity", ["search.margin=80", "search.margin=90"]).search.margin == 90  # the last wins


@pytest.mark.parametrize("override, message", [
    ("perspective.size=[0,0]", "--set perspective.size=[0,0]: perspective.size.0: Input should be greater than 0"),
    ("perspective.reference_size=[1280,-720]", "perspective.reference_size.1: Input should be greater than 0"),
    ("perspective.src=[[585,460],[585,460],[1126,720],[695,460]]", "perspective.src: expected a convex quad"),
    ("perspective.src=[[0,0],[100,100],[200,200],[300,300]]", "perspective.src: expected a convex quad"),  # collinear
    ("perspective.dst=[[320,0],[960,720],[320,720],[960,0]]", "perspective.dst: expected a convex quad"),  # crossed
    ("perspective.dst=[[960,0],[960,720],[320,720],[320,0]]", "perspective: dst: its corners go round the other way"),
    ("threshold.hls_l=[250,200]", "threshold.hls_l: expected 0 <= low <= high <= 255"),
    ("threshold.direction=[0,2]", "threshold.direction: expected 0 <= low <= high"),
    ("tracking.lane_width_m=[4.6,2.8]", "tracking.lane_width_m: expected low <= high"),
    ("tracking.measurement_noise=[2e-5,0,3]", "tracking.measurement_noise.1: Input should be greater than 0"),
    ("tracking.process_noise=[-1,1,1]", "tracking.process_noise.0: Input should be greater than 0"),
    ("overlay.lane_color=[0,256,0]", "overlay.lane_color.1: Input should be less than or equal to 255"),
    ("output.preset=quick", "output.preset: Input should be 'ultrafast'"),
    ("camera.calibration=missing.json", "camera.calibration: file not found"),
    ("search.margn=80", "--set search.margn=80: search.margn: unknown key"),
    ("search=3", "--set search=3: search: Input should be"),
    ("search.margin", "--set search.margin: expected section.key=value"),
    ("name.first=x", "--set name.first=x: name is not a section"),
])
def test_bad_values_are_one_line_errors_naming_the_override(override, message):
    with pytest.raises(ConfigError) as error:
        load_config("udacity", [override])
    assert message in str(error.value) and "\n" not in str(error.value)
    assert str(error.value).startswith(f"--set {override}: ")


def test_errors_name_the_file_unless_an_override_set_the_key(tmp_path):
    preset = write(tmp_path / "bad.toml", "[output]\ncrf = 99\n")
    with pytest.raises(ConfigError, match=rf"^{preset}: output.crf: Input should be less than or equal to 51$"):
        load_config(preset, ["search.margin=80"])
    assert load_config(preset, ["output.crf=20"]).output.crf == 20  # an override mends the file
    with pytest.raises(ConfigError, match=r"^--crf 60: output.crf: .*51$"):
        load_config(preset, flags={"--crf 60": "output.crf=60"})
    broken = write(tmp_path / "broken.toml", "[search\n")
    with pytest.raises(ConfigError, match=rf"^{broken}: not valid TOML"):
        load_config(broken)


def test_cli_flag_errors_name_the_flag(capsys):
    assert main(["process", "--crf", "99", "--frames", "1"]) == 1
    assert capsys.readouterr().err == ("lanetrack process: error: --crf 99: output.crf:"
                                       " Input should be less than or equal to 51\n")


def test_an_empty_preset_loads_and_an_uncalibrated_one_needs_ym_per_px(tmp_path, capsys):
    empty = write(tmp_path / "empty.toml", "")
    config = load_config(empty)
    assert config == LanetrackConfig()  # every key is optional
    assert config.camera.calibration is None and config.perspective.ym_per_px is None
    with pytest.raises(ConfigError, match="perspective.ym_per_px must be set for an uncalibrated camera"):
        build_birdseye(camera_for(config, (1280, 720)), config.perspective)
    out = tmp_path / "o.mp4"
    assert main(["process", "--config", str(empty), "--frames", "2", "-o", str(out), "--quiet"]) == 1
    assert capsys.readouterr().err.count("\n") == 1 and not out.exists()
    assert main(["process", "--config", str(empty), "--set", "perspective.ym_per_px=0.05", "--frames", "2",
                 "-o", str(out), "--quiet"]) == 0


def test_every_key_is_described_and_config_show_is_a_preset_that_gives_the_same_config(tmp_path):
    models: list[type[BaseModel]] = [LanetrackConfig, *(type(model) for _, model in LanetrackConfig())]
    undescribed = [f"{model.__name__}.{key}" for model in models if issubclass(model, BaseModel)
                   for key, field in model.model_fields.items()
                   if not field.description and not issubclass(field.annotation or object, BaseModel)]
    assert undescribed == []
    config = load_config("p1", ["search.margin=77"])
    shown = config_to_toml(config)
    assert "margin = 77  # half width of a sliding window\n" in shown
    assert "# calibration = (unset)  # " in shown  # unset keys are commented out
    assert load_config(write(tmp_path / "shown.toml", shown)) == config
    assert tomllib.loads(shown)["perspective"]["ym_per_px"] == 0.08
