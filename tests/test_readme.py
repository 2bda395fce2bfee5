"""The README's promises: its two commands, CI running the test one, its tour, and its
shape as a manual (its length, its table of contents, its links into docs/)."""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("```bash\n", 1)[1].split("```", 1)[0]
    return [line for line in block.splitlines() if line.strip()]


def test_readme_opens_with_install_and_demo_then_install_and_tests():
    commands = _readme_commands()
    assert len(commands) == 2
    assert commands[0].endswith("rover-sim demo")
    assert commands[1].endswith("python -m pytest")
    head = (ROOT / "README.md").read_text().split("```bash", 1)[0]
    assert head.strip() == "# rover-sim", "the two commands must be the README's first lines"


def test_ci_calls_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert _readme_commands()[1] in ci


def _tour() -> list[str]:
    """The README tour's commands, one per line (continuations joined, comments dropped)."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## A short tour", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    joined = block.replace("\\\n", " ")
    return [
        " ".join(line.split("#", 1)[0].split())
        for line in joined.splitlines()
        if line.split("#", 1)[0].strip()
    ]


#: What each tour command gets added to run as a smoke test: argparse takes a repeated
#: flag's last value, so the tour's own options stay and only the size shrinks.
SMOKE = {
    "rover-sim run": ["--samples", "11", "--no-render", "--quiet"],
    "rover-sim compare": ["--samples", "11", "--seeds", "0", "--quiet"],
    "rover-sim campaign": ["--only", "terrains=parabola", "--only", "seeds=0", "--quiet"],
    "python scripts/reproduce_paper.py": ["--smoke", "--workers", "2"],
    "python scripts/bench_slip.py": ["--smoke"],
    "python -m rover_sim.examples.env_rollout": ["--smoke"],
}


def test_every_tour_line_says_how_long_it_takes():
    text = (ROOT / "README.md").read_text()
    block = text.split("## A short tour", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    commands = [line for line in block.replace("\\\n", " ").splitlines() if line.strip()]
    for line in commands:
        assert re.search(r"#.*\b(\d+(\.\d+)?\s*(s|min|h)|instant)\b", line), f"no time given: {line}"


@pytest.mark.slow
def test_every_tour_line_runs_in_a_smoke_version(tmp_path):
    (tmp_path / "scripts").symlink_to(ROOT / "scripts")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for command in _tour():
        words = shlex.split(command)
        extra = next((v for k, v in SMOKE.items() if command.startswith(k)), [])
        if words[0] == "rover-sim":
            words = [sys.executable, "-m", "rover_sim", *words[1:]]
        elif words[0] == "python":
            words = [sys.executable, *words[1:]]
        result = subprocess.run(
            [*words, *extra], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900
        )
        assert result.returncode == 0, f"{command}\n{result.stderr[-2000:]}"


def test_every_run_folder_a_tour_line_reads_is_written_by_an_earlier_line():
    written: set[str] = set()
    for command in _tour():
        words = command.split()
        reads = [w for w in words if w.startswith("runs/")]
        out = words[words.index("--out") + 1] if "--out" in words else None
        for folder in set(reads) - {out}:
            assert folder in written, f"{command!r} reads {folder}, which no earlier tour line writes"
        if out is not None:
            written.add(out)


def readme_run_folder_files() -> set[str]:
    """The files the README's run-folder table lists."""
    section = (ROOT / "README.md").read_text().split("## Run folders", 1)[1].split("\n#", 1)[0]
    return {
        name
        for line in section.splitlines()
        if line.startswith("| `")
        for name in re.findall(r"`([\w.]+\.\w+)`", line.split("|")[1])
    }


def test_the_run_folder_table_lists_every_file_a_run_writes():
    from rover_sim.records.figures import FIGURE_NAMES, PHYSICS_FIGURE_NAMES

    every = {"run.mcap", "metrics.json", "prediction.npz", "video.mp4", *FIGURE_NAMES, *PHYSICS_FIGURE_NAMES}
    assert readme_run_folder_files() == every


#: The README is a manual: about 400 lines, the rest in docs/.
MAX_README_LINES = 420


def test_the_readme_stays_short():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines; move detail into docs/"


def _prose(text: str) -> str:
    """``text`` without its fenced code blocks and inline code spans."""
    return re.sub(r"`[^`\n]*`", "", re.sub(r"^```.*?^```", "", text, flags=re.S | re.M))


def _anchors(text: str) -> set[str]:
    """GitHub's anchors for the Markdown headings of ``text``: lower case, punctuation
    dropped, spaces as hyphens."""
    headings = re.findall(r"^#+ (.+)$", re.sub(r"^```.*?^```", "", text, flags=re.S | re.M), re.M)
    return {re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-") for heading in headings}


def _links(path: Path) -> list[str]:
    return re.findall(r"\]\(([^)\s]+)\)", _prose(path.read_text()))


def test_the_table_of_contents_links_every_section_to_its_heading():
    text = (ROOT / "README.md").read_text()
    contents = text.split("## Contents\n", 1)[1].split("\n## ", 1)[0]
    linked = re.findall(r"\]\(#([^)]+)\)", contents)
    assert set(linked) <= _anchors(text), f"no such heading: {sorted(set(linked) - _anchors(text))}"
    sections = {
        re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        for heading in re.findall(r"^## (.+)$", _prose(text), re.M)
    } - {"contents"}
    assert sections <= set(linked), f"sections missing from the contents: {sorted(sections - set(linked))}"


@pytest.mark.parametrize(
    "page", ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]
)
def test_every_link_to_a_page_or_heading_resolves(page):
    source = ROOT / page
    for link in _links(source):
        if re.match(r"[a-z]+:", link):
            continue  # a web address
        target, _, anchor = link.partition("#")
        path = (source.parent / target).resolve() if target else source
        assert path.exists(), f"{page} links to {link}, which does not exist"
        if anchor and path.suffix == ".md":
            assert anchor in _anchors(path.read_text()), f"{page} links to {link}: no such heading"


def test_the_readme_links_every_docs_page():
    linked = {
        (ROOT / link.partition("#")[0]).resolve()
        for link in _links(ROOT / "README.md")
        if link.startswith("docs/")
    }
    pages = set((ROOT / "docs").glob("*.md"))
    assert pages <= linked, f"docs pages the README does not link: {sorted(p.name for p in pages - linked)}"
