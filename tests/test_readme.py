"""The README's two commands are the ones CI and users run."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def readme_commands():
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```sh\n(.+?)\n```", text)[:2]


def test_readme_opens_with_two_commands_using_the_venv():
    text = (ROOT / "README.md").read_text()
    main_job, tests = readme_commands()
    assert text.index(main_job) < 100
    for cmd in (main_job, tests):
        assert cmd.startswith("python3 -m venv .venv && .venv/bin/pip install")
    assert ".venv/bin/usdsprite demo" in main_job
    assert "pytest" in tests


def test_ci_runs_the_readme_test_command():
    _, tests = readme_commands()
    assert tests in (ROOT / ".ci" / "run").read_text()
