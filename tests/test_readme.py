"""The README is for users: its two commands are the ones CI and users run, it stays short,
and its benchmark rows are the ones the benchmarks wrote into docs/benchmarks."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def readme_commands():
    return re.findall(r"```sh\n(.+?)\n```", README)[:2]


def test_readme_opens_with_two_commands_using_the_venv():
    main_job, tests = readme_commands()
    assert README.index(main_job) < 100
    for cmd in (main_job, tests):
        assert cmd.startswith("python3 -m venv .venv && .venv/bin/pip install")
    assert ".venv/bin/usdsprite demo" in main_job
    assert "pytest" in tests


def test_ci_runs_the_readme_test_command_with_every_test():
    _, tests = readme_commands()
    full = re.findall(r"```sh\n(.+?)\n```", README)[2]
    assert full.endswith("pytest -m 'slow or not slow'")
    ci = (ROOT / ".ci" / "run").read_text()
    assert tests + " -m 'slow or not slow'" in ci


def test_the_readme_is_short_and_keeps_no_diary():
    assert len(README.splitlines()) <= 300
    for text in (README, *(p.read_text() for p in (ROOT / "docs").rglob("*.md"))):
        for word in ("stop before", "the last stop", "not kept", "load average", "alternated pairs"):
            assert word not in text


def _benchmark_rows():
    """(page, row) for every table row under a link to a benchmark page in the README."""
    page, out = None, []
    for line in README.splitlines():
        link = re.search(r"\]\((docs/benchmarks/[\w.]+\.md)\)", line)
        if link:
            page = link.group(1)
        elif line.startswith("| ") and page and not line.startswith("| measure |"):
            out.append((page, line))
        elif line.startswith("## ") and page:
            page = None if "Benchmarks" not in line else page
    return out


ROWS = _benchmark_rows()


def test_every_benchmark_has_rows_in_the_readme():
    pages = {p for p, _ in ROWS}
    for name in ("match_quality", "match_bound", "match_speed", "render_speed", "track_quality",
                 "track_speed", "steer_speed"):
        assert f"docs/benchmarks/{name}.md" in pages, name


@pytest.mark.parametrize("page, row", ROWS, ids=[f"{p.split('/')[-1]}:{i}" for i, (p, _) in enumerate(ROWS)])
def test_a_readme_benchmark_row_is_the_one_its_benchmark_wrote(page, row):
    text = (ROOT / page).read_text()
    assert row in text.splitlines(), f"{row!r} is not in {page}: rerun the benchmark with --markdown"


def test_every_link_in_the_docs_leads_somewhere():
    for md in [ROOT / "README.md", *(ROOT / "docs").rglob("*.md")]:
        for target in re.findall(r"\]\(([^)#:]+)\)", md.read_text()):
            assert (md.parent / target).exists(), f"{md.relative_to(ROOT)} links to {target}"
