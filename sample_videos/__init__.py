"""The embedded sample: a synthetic clip and its exact ground truth (README.md here says how it is made).

Installed as the data package `lanetrack.sample` (pyproject.toml maps this folder), so the CLI's
default input is found in a checkout and in an install alike (an editable install finds a mapped
folder only as a regular package, hence this file); `lanetrack.config` names the files.
"""
