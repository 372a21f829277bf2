"""The documentation holds what it promises: every option of every command on docs/commands.md,
and every link of the README and the docs pointing at a page (and heading) that exists."""

from __future__ import annotations

import argparse
import re

from lanetrack_cli.cli import build_parser

from tests.support.paths import PROJECT_ROOT

DOCS = PROJECT_ROOT / "docs"
LINK = re.compile(r"\]\(([^)#\s]+)?(?:#([^)\s]+))?\)")


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading."""
    return re.sub(r"[^a-z0-9 _-]", "", heading.lower()).strip().replace(" ", "-")


def test_every_option_of_every_command_is_on_the_commands_page():
    page = (DOCS / "commands.md").read_text(encoding="utf-8")
    [commands] = [action for action in build_parser()._actions if isinstance(action, argparse._SubParsersAction)]
    missing = [f"{name} {option}" for name, parser in commands.choices.items() for action in parser._actions
               for option in action.option_strings if option.startswith("--") and f"{option}" not in page]
    assert missing == []


def test_the_readme_and_the_docs_link_to_what_exists():
    pages = [PROJECT_ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
    broken = []
    for page in pages:
        for target, anchor in LINK.findall(page.read_text(encoding="utf-8")):
            if target.startswith(("http://", "https://")):
                continue
            linked = page.parent / target if target else page
            if not linked.exists():
                broken.append(f"{page.name}: {target}")
            elif anchor and linked.suffix == ".md":
                headings = re.findall(r"^#+ (.*)$", linked.read_text(encoding="utf-8"), re.MULTILINE)
                if anchor not in map(_anchor, headings):
                    broken.append(f"{page.name}: {target}#{anchor}")
    assert broken == []


def test_the_readme_is_short_with_the_set_up_first():
    lines = (PROJECT_ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 300
    assert [number for number, line in enumerate(lines) if line.startswith("python3 -m venv")][-1] < 60
