"""lanetrack's command-line application (the library is `lanetrack`)."""
