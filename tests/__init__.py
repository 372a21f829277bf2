"""The test suite, laid out as the package is.

- unit/<layer>/: one layer's modules, in-process (unit/ itself: config.py and the property tests
  that cross the layers).
- integration/: the command line in subprocesses and whole runs (batch, failures, install, the
  Python API, the pinned reference results, the scenarios' acceptance).
- realtime/: live streams, cameras and real-time pacing; marked `realtime` and `slow`.
- support/: what several test modules share (paths to the data, drawn masks, test streams, the
  fake camera driver, readers of outputs); test modules import it as `tests.support.<module>`
  and never import each other. The fixtures are in conftest.py.
"""
