"""The presets (one TOML per camera) and the Udacity calibration.

Installed as the data package `lanetrack.presets` (pyproject.toml maps this folder), so
`lanetrack.config` finds them through importlib.resources in a checkout and in an install alike
(an editable install finds a mapped folder only as a regular package, hence this file).
"""
