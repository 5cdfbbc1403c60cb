"""The README's two commands stay true: CI runs exactly the test command, and the demo command names `ebtas demo`."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def indented_commands() -> list[str]:
    return [line.strip() for line in (ROOT / "README.md").read_text().splitlines()
            if line.startswith("    python3 -m venv")]


def test_ci_runs_exactly_the_readme_test_command():
    commands = indented_commands()
    test_cmd = [c for c in commands if "pytest" in c]
    assert len(test_cmd) == 1
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert test_cmd[0] in ci_lines


def test_demo_command_runs_the_demo():
    demo = [c for c in indented_commands() if "pytest" not in c]
    assert len(demo) == 1 and demo[0].endswith("ebtas demo")
