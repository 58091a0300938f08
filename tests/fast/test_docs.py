"""The docs hold together: every relative Markdown link resolves (file and #anchor, GitHub heading slugs), the
reference docs carry no dates and no issue numbers (dated measurements live in docs/results/), and the README stays
a front door."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
DATE = re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b")
ISSUE = re.compile(r"\bissues? ?#?\d+\b", re.I)


def markdown_files() -> list[Path]:
    return [ROOT / "README.md", ROOT / "CHANGELOG.md"] + sorted((ROOT / "docs").rglob("*.md")) + \
        sorted(p for p in ROOT.glob("*/README.md"))


def slug(heading: str) -> str:
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    out, fence = set(), False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            fence = not fence
        if not fence and re.match(r"#{1,6} ", line):
            out.add(slug(line.lstrip("#")))
    return out


def test_every_relative_link_resolves():
    broken = []
    for f in markdown_files():
        text = re.sub(r"```.*?```", "", f.read_text(), flags=re.S)
        text = re.sub(r"`[^`\n]*`", "", text)
        for target in LINK.findall(text):
            if re.match(r"[a-z]+://", target) or target.startswith("mailto:"):
                continue
            path, _, anchor = target.partition("#")
            dest = (f.parent / path).resolve() if path else f
            if not dest.exists():
                broken.append(f"{f.relative_to(ROOT)}: {target} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                broken.append(f"{f.relative_to(ROOT)}: {target} (no such heading)")
    assert not broken, "\n".join(broken)


def test_reference_docs_are_not_dated_and_name_no_issue():
    dated = [p.name for p in (ROOT / "docs").glob("*.md") if DATE.search(p.read_text())]
    assert not dated, f"dated text in reference docs (it belongs in docs/results/): {dated}"
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    named = [f for f in tracked if f != "CHANGELOG.md" and not f.startswith(".ci") and Path(ROOT / f).is_file()
             and f.endswith((".py", ".md", ".j2", ".toml")) and ISSUE.search((ROOT / f).read_text(errors="ignore"))]
    assert not named, f"issue numbers (name the behaviour instead): {named}"


def test_readme_is_a_front_door():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 160
    for command in ("make install", "make test", "make specimen-poly"):
        assert command in readme
