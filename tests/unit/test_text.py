"""Counts for people: the noun in the singular for one, in the plural otherwise."""

from lanetrack.text import counted


def test_counted_words_one_in_the_singular():
    assert counted(1, "frame") == "1 frame"
    assert [counted(n, "core") for n in (0, 2)] == ["0 cores", "2 cores"]
    assert counted(3, "lane change") == "3 lane changes" and counted(2, "body", "bodies") == "2 bodies"
