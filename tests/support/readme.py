"""The Python examples of a Markdown page's section, as the tests run them."""

from __future__ import annotations

import re
from pathlib import Path

EXAMPLE = re.compile(r"^```python\n(.*?)^```", re.DOTALL | re.MULTILINE)


def python_examples(page: Path, heading: str) -> list[str]:
    """The ```python blocks of the section under `heading` (a line such as `## Python API`), up
    to the next heading of its level or higher."""
    level = heading.split(" ", 1)[0]
    text = page.read_text(encoding="utf-8")
    pattern = rf"^{re.escape(heading)}\n(.*?)(?=^#{{1,{len(level)}}} |\Z)"
    section = re.search(pattern, text, re.DOTALL | re.MULTILINE)
    assert section is not None, f"{page.name} has no section {heading!r}"
    return EXAMPLE.findall(section.group(1))
