"""Reports people look at: one self-contained HTML page per video (`video`) and one per batch
(`batch`), built from the telemetry and the batch summary (`page` the HTML, `plots` the SVG
plots, `thumbnails` the frames)."""
