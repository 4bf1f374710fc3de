"""Every relative link in the README and ``docs/`` points at a file that exists and, where it names
one, at a heading of that file (GitHub's anchors), so moving or renaming a section cannot leave a
dead link behind."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^(```|~~~)")


def _prose(text: str) -> list[str]:
    """The page's lines outside fenced code blocks."""
    lines, inside = [], False
    for line in text.splitlines():
        if FENCE.match(line.strip()):
            inside = not inside
        elif not inside:
            lines.append(line)
    return lines


@cache  # a page is read once however many links name it
def anchors(page: Path) -> frozenset[str]:
    """GitHub's anchors of ``page``'s headings: lower case, punctuation dropped, spaces as hyphens,
    a repeated heading numbered ``-1``, ``-2``, …"""
    seen: dict[str, int] = {}
    out = set()
    for line in _prose(page.read_text(encoding="utf-8")):
        match = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not match:
            continue
        slug = re.sub(r"[^\w\- ]", "", match.group(1).lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return frozenset(out)


def test_anchor_rule_matches_github():
    page = ROOT / "docs" / "real_data.md"
    assert "why-the-native-model-lost-first-diagnosis-ethucy-univ-held-out-seed-0" in anchors(page)
    assert "trained-models-best-of-20" in anchors(page)


def test_every_relative_link_resolves():
    dead = []
    for page in PAGES:
        for line in _prose(page.read_text(encoding="utf-8")):
            for target in LINK.findall(line):
                if re.match(r"[a-z]+:", target):  # http(s), mailto: not checked offline
                    continue
                path, _, anchor = target.partition("#")
                dest = (page.parent / path).resolve() if path else page
                if not dest.exists():
                    dead.append(f"{page.relative_to(ROOT)}: {target} (no such file)")
                elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                    dead.append(f"{page.relative_to(ROOT)}: {target} (no heading with that anchor)")
    assert not dead, "dead links:\n" + "\n".join(dead)
