"""The README's promises: its two commands, and CI running the test one."""

from pathlib import Path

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
