"""The README's set-up commands are the ones CI runs."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_ci_runs_the_readme_install_and_test_commands():
    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Set up, run, test", 1)[1].split("```sh", 1)[1].split("```", 1)[0]
    install, run, test = [line.strip() for line in block.strip().splitlines()]
    assert run == "roburoc sim"
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert ci.index(install) < ci.index(test)
