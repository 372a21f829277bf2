"""The package list, found from the folders: every package of the library (lanetrack/ and its
layers) and of the command-line application (app/, installed as lanetrack_cli), plus the two data
packages (configs/, sample_videos/) that `[tool.setuptools.package-dir]` in pyproject.toml maps
into the library. Everything else is in pyproject.toml."""

from setuptools import find_packages, setup

setup(packages=[
    *find_packages(include=["lanetrack", "lanetrack.*"]),
    "lanetrack_cli", *(f"lanetrack_cli.{name}" for name in find_packages("app")),
    "lanetrack.presets", "lanetrack.sample",
])
