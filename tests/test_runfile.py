"""Run files (issue 14): ``python -m commanding_sensors run RUN.toml`` runs what the
file declares; every error names the file, the entry and the field, before the run."""

from __future__ import annotations

from pathlib import Path

import pytest

from commanding_sensors.__main__ import main as cli
from commanding_sensors.tooling.runfile import RunFileError, load_run_file, plan
from commanding_sensors.tooling.trace import read_trace

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "examples" / "runs"
WORLDS = ROOT / "examples" / "worlds"


def _write(folder: Path, text: str, name: str = "run.toml") -> Path:
    path = folder / name
    path.write_text(f'world = "{WORLDS / "wall_between.toml"}"\n' + text)
    return path


@pytest.mark.parametrize("name", ["experiment1", "experiment2", "experiment3", "front_stop"])
def test_every_shipped_run_file_plans(name: str) -> None:
    path = RUNS / f"{name}.toml"
    experiment, world, extra = plan(path, load_run_file(path))
    assert extra and world is None  # the experiment's own world: its criteria apply
    assert experiment.name == name


def test_a_run_file_runs_as_its_runner_does(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = ["run", str(RUNS / "experiment3.toml"), "--quiet", "--out", str(out), "--duration", "8"]
    assert cli(argv) == 1  # 8 s is not enough to pass a door
    printed = capsys.readouterr().out
    assert "result: FAILED: still in the hallway" in printed  # experiment 3's own criteria
    header = read_trace(out / "experiment3-seed1.jsonl").header
    assert [(c.name, c.priority) for c in header.clients] == [
        ("Collision Avoidance", 1),
        ("Door Finder", 5),
        ("Simple Navigation", 9),
    ]


def test_a_client_beside_its_run_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "mine.py").write_text(
        "from commanding_sensors import Command\n"
        "class Forward:\n"
        "    def __init__(self, speed: float, priority: int = 4):\n"
        "        self.name, self.priority, self.speed = 'Forward', priority, speed\n"
        "    def react(self, frame):\n"
        "        return Command.go_forward(self.speed)\n"
    )
    path = _write(
        tmp_path,
        'duration = 5.0\n[[clients]]\nclient = "mine:Forward"\nparams = { speed = 0.2 }\n'
        '[outputs]\ntrace = "' + str(tmp_path / "t.jsonl") + '"\n',
    )
    assert cli(["run", str(path), "--quiet"]) == 0
    assert "Forward: " in capsys.readouterr().out
    assert read_trace(tmp_path / "t.jsonl").header.clients[0].priority == 4


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("seed = -1\n", "field seed"),
        ("duration = nan\n", "field duration"),
        ('robot = "usb"\n', "is neither 'sim', "),
        ("colour = 1\n", "field colour"),
        ("", "field clients: none"),
        ('[[clients]]\nclient = "Navigator"\n', "entry clients[0], field clients[0].client"),
        (
            '[[clients]]\nclient = "commanding_sensors.clients:Navigator"\npriority = 0\n',
            "entry clients[0], field clients[0].priority",
        ),
        (
            '[[clients]]\nclient = "commanding_sensors.clients:Navigator"\n'
            "params = { speed = 'fast' }\n",
            "entry clients[0]: field params.speed",
        ),
        ('[[clients]]\nclient = "no_such:Thing"\n', "entry clients[0]: cannot import no_such"),
        ('experiment = "experiment9"\n', "field experiment"),
        ("a = " + "[" * 50_000 + "]" * 50_000 + "\n", "nested too deeply"),
        ("world = 3 4\n", "not valid TOML"),
    ],
)
def test_a_bad_run_file_names_the_file_entry_and_field(
    tmp_path: Path, text: str, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, text)
    assert cli(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and says in err, err
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_a_run_file_that_is_not_text_is_named(tmp_path: Path) -> None:
    path = tmp_path / "run.toml"
    path.write_bytes(b"\xff\xfe world")
    with pytest.raises(RunFileError, match=f"{path}: not UTF-8"):
        load_run_file(path)
