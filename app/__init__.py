"""lanetrack's command-line application (the library is `lanetrack`).

Installed as the package `lanetrack_cli` (a top-level `app` would collide with other projects'); its
modules import each other relatively, so nothing depends on the folder's name.
"""
