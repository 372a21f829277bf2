"""Helpers the test modules share: imported as `tests.support.<module>`, never from a test module."""
