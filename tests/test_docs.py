"""The documentation a user reads holds: a README of at most 300 lines whose test command
is the one CI runs, links that resolve, every verb of the CLI in its table, and no line of
the repository that narrates how the software got here."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
#: a numbered work period (not a zenoh session of 2 s), a log of paired experiments, an
#: issue to come: history, which belongs in the closing notes and git log. Spelled in
#: pieces so that this file does not match itself.
HISTORY = re.compile("|".join([r"\bsessions? [0-9]+(?!(\.[0-9]+)? ?(s|ms|seconds?)\b)",
                               r"\bA" + r"/B\b", "later" + " issue"]), re.IGNORECASE)


def test_the_readme_is_short_and_its_test_command_is_what_ci_runs():
    text = README.read_text()
    assert len(text.splitlines()) <= 300
    commands = [line.strip() for line in text.splitlines()
                if line.startswith("python3 -m venv .venv &&")]
    assert len(commands) == 2, commands  # the quick start: the demo, then the tests
    assert commands[0].endswith("swarm up") and "pytest" in commands[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert commands[1] in ci.splitlines()


@pytest.mark.parametrize("doc", [README, *DOCS], ids=lambda p: p.name)
def test_every_relative_link_resolves(doc):
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", doc.read_text())
    local = [x for x in links if "://" not in x]
    assert local or doc != README
    missing = [x for x in local if not (doc.parent / x).exists()]
    assert not missing, f"{doc.name}: {missing}"


def test_the_readme_links_every_reference_document():
    text = README.read_text()
    for doc in ("reproduction", "benchmarks", "architecture", "operations"):
        assert f"](docs/{doc}.md)" in text, doc
        assert (ROOT / "docs" / f"{doc}.md").exists()


def test_every_verb_of_the_cli_is_in_the_readmes_table():
    from swarm.cli import build_parser

    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    table = README.read_text()
    missing = [v for v in sub.choices if f"| `swarm {v}` |" not in table]
    assert not missing, missing


def test_no_line_of_the_repository_narrates_its_history():
    """The pattern of the docs issue's check (`git grep -n -i -P ...`), over every file git
    tracks (text files; a zenoh "session" and a duration such as "session 2 s" are fine)."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True, timeout=60).stdout.split()
    found = []
    for name in files:
        path = ROOT / name
        try:
            text = path.read_text()
        except (UnicodeDecodeError, FileNotFoundError, IsADirectoryError):
            continue
        found += [f"{name}:{i}: {line.strip()[:120]}"
                  for i, line in enumerate(text.splitlines(), 1) if HISTORY.search(line)]
    assert not found, "\n".join(found[:20])


def test_the_history_pattern_catches_what_it_is_for():
    """The positive control: the pattern finds a diary line, a log of paired runs and a
    promise, and passes a zenoh session and a duration."""
    for line in ("sess" "ion 16's three runs", "measured in sess" "ions 9-15",
                 "an A" "/B pair", "built in a later" " issue"):
        assert HISTORY.search(line), line
    for line in ("close the zenoh session", "the session 2 s after", "session 0.5 ms later"):
        assert not HISTORY.search(line), line
