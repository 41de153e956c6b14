"""The README's Python examples run as written (from the repository's root)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.DOTALL)
RUNNABLE = [block for block in BLOCKS if "asyncio.run(" in block or "clock.run(" in block]


def test_the_readme_has_runnable_examples() -> None:
    assert len(RUNNABLE) >= 2


@pytest.mark.parametrize("block", RUNNABLE, ids=lambda b: b.strip().splitlines()[0][:40])
def test_a_readme_example_runs(block: str) -> None:
    done = subprocess.run(
        [sys.executable, "-c", block], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    if "print(won.outcome" in block:
        assert done.stdout.strip() == "accepted rejected TURN-LEFT(angle=20)"
    if "FrontStop" in block:
        assert "Accepted STOP from 1" in done.stderr  # logging goes to stderr


# -- every command the README shows (issue 14) -------------------------------------

TEXT = (ROOT / "README.md").read_text()
_PLACEHOLDERS = {
    c for c in re.findall(r"python -m [^`\n#]+", TEXT) if re.search(r"\b[A-Z]{2,}\b", c)
}
COMMANDS = list(
    dict.fromkeys(
        c.strip()
        for c in re.findall(r"(?:\.venv/bin/)?python -m [^`\n#]+", TEXT)
        if c not in _PLACEHOLDERS
    )
)
"""``python -m ...`` in code blocks and inline code, in the README's order (a
reader's: a trace is written before it is replayed); those with a placeholder
(``NAME``) are not commands one can run as written."""

CHECKED_BY_PARSING = {
    "pytest": "the test suite itself",
    "benchmarks.": "minutes each on an idle machine; CI runs them",
    "commanding_sensors.emulator": "serves a port until stopped: run below, with the next",
    "--robot serial:": "needs the emulator's port: run below, shortened to 3 s",
    "--live": "a real-time run served to Foxglove, a minute and more: test_foxglove_live runs one",
    "--robot pioneer:": "needs a Pioneer (or its emulator: tests/test_pioneer_experiments.py)",
    "commanding_sensors serve": "serves until its remote clients come: tests/test_remote*.py",
    "commanding_sensors watch": "a live view until Ctrl-C: tests/test_remote.py draws it",
    "examples.remote_client": "needs a server: tests/test_remote_processes.py runs it",
}
"""Commands checked by parsing only (their module exists and takes ``--help``, or
their options parse), and why; every other command is run as written."""

QUICK_START = ".venv/bin/python -m examples.experiment1"


def _argv(command: str) -> list[str]:
    words = command.split()
    assert words[0].endswith(("python", "python3")), command
    return [sys.executable, *words[1:]]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh folder that sees the repository's examples as its own (the README's
    paths are relative to the repository's root), with the quick start run in it
    (the replay command reads its trace)."""
    folder = tmp_path_factory.mktemp("readme")
    (folder / "examples").symlink_to(ROOT / "examples")
    done = subprocess.run(
        _argv(QUICK_START), cwd=folder, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    (folder / "quick_start.out").write_text(done.stdout)
    return folder


def test_the_readme_shows_commands() -> None:
    assert QUICK_START in COMMANDS and len(COMMANDS) >= 15


def test_the_quick_start_prints_what_the_readme_shows(workdir: Path) -> None:
    """Every line of the README's sample output but the elided ones and the wall
    time is printed as shown."""
    sample = re.search(r"```\n(Server starts as process 0.*?)```", TEXT, re.DOTALL)
    assert sample is not None
    printed = (workdir / "quick_start.out").read_text().splitlines()
    for line in sample.group(1).splitlines():
        if line in ("", "...") or "of wall time" in line:
            continue
        assert line in printed, line
    wall = [line for line in printed if "of wall time" in line]
    assert wall and wall[0].startswith("seed 1; 96.7 s of robot time in ")


@pytest.mark.parametrize("command", COMMANDS)
def test_a_readme_command_works(command: str, workdir: Path) -> None:
    argv = _argv(command)
    reason = next((why for key, why in CHECKED_BY_PARSING.items() if key in command), None)
    if reason is not None:
        module = argv[argv.index("-m") + 1]
        if module == "pytest":
            assert importlib.util.find_spec("pytest") is not None
            return
        if module.startswith("benchmarks."):
            assert importlib.util.find_spec(module) is not None, module
            return
        argv = [argv[0], "-m", module, "--help"]  # the module exists and parses
    done = subprocess.run(argv, cwd=workdir, capture_output=True, text=True, timeout=600)
    assert done.returncode in (0, 1), f"{command}: {done.stderr}"  # 1: a run that failed
    if reason is None and "examples.streams" in command:
        assert "hold 0.3 s:" in done.stdout and "switched 2 times" in done.stdout, done.stdout
    elif reason is None and ("examples." in command or " run " in command):
        assert "result: success" in done.stdout, done.stdout


def test_the_readme_behaviour_runs_from_any_folder(tmp_path: Path) -> None:
    block = next(b for b in BLOCKS if "EXPERIMENT = Experiment(" in b)
    (tmp_path / "front_stop.py").write_text(block)
    done = subprocess.run(
        [sys.executable, "front_stop.py", "--quiet"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "result: success" in done.stdout
    assert (tmp_path / "out" / "front_stop-seed1.jsonl").is_file()


def test_the_readme_serial_commands_run_against_the_emulator(workdir: Path) -> None:
    """The README's two serial commands, the run shortened to 3 robot seconds."""
    serve = next(c for c in COMMANDS if "commanding_sensors.emulator --" in c)
    drive = next(c for c in COMMANDS if "--robot serial:" in c)
    emulator = subprocess.Popen(
        _argv(serve), cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert emulator.stdout is not None
        port = emulator.stdout.readline().strip()  # the README: "prints the port"
        assert port.startswith("/dev/"), emulator.stderr.read() if emulator.stderr else ""
        argv = [*_argv(re.sub(r"serial:\S+", f"serial:{port}", drive)), "--duration", "3"]
        done = subprocess.run(argv, cwd=workdir, capture_output=True, text=True, timeout=300)
        assert done.returncode == 1, done.stderr  # 3 s do not reach the goal
        assert "bumper contacts: 0" in done.stdout and "result: FAILED" in done.stdout
    finally:
        emulator.terminate()
        emulator.communicate(timeout=60)
