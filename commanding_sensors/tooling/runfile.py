"""Run files: a whole run declared in TOML, ``python -m commanding_sensors run RUN.toml``.

What twist_mux users write in YAML, for this library: the world, the robot, the
clients with their priorities and parameters, how long, the seed, and where the
trace and the figure go::

    world = "../worlds/hallway.toml"     # relative to this file
    experiment = "experiment1"           # optional: its criteria and its end
    robot = "sim"                        # or "serial:/dev/ttyUSB0@9600"
    duration = 180.0                     # robot seconds (default: the experiment's, or 120)
    seed = 1
    noise = true                         # sonar noise
    realtime = false

    [[clients]]                          # highest priority first, as the roster prints them
    client = "commanding_sensors.clients:Navigator"   # MODULE:NAME, a class or a factory
    priority = 9                         # optional: the client's own otherwise
    params = { speed = 0.3 }             # its keyword arguments

    [outputs]                            # relative to where you run; all optional
    trace = "out/mine.jsonl"             # default FOLDER/STEM.jsonl (STEM: this file's name)
    plot = "out/mine.png"                # default: the trace's path with .png
    folder = "out"

A client is made by calling ``MODULE:NAME`` with ``params`` as keyword arguments,
each validated against the parameter's annotation (a table becomes a pydantic
config, ``sensors = { "LS-FRWD" = {...} }``); a parameter named ``world`` that
``params`` does not give is passed the run's :class:`~commanding_sensors.sim.World`.
The run file's own folder is searched for ``MODULE`` first, so a client can live
beside its run file.  ``experiment`` names one of the shipped experiments
(``experiment1``) or any ``MODULE:NAME`` of an :class:`Experiment`: its criteria
judge the run when the world is its own (else they are skipped, and the summary
says so), its ``finished`` may end it early, and its clients are used when the
file lists none.

``python -m commanding_sensors run NAME`` runs the shipped run file ``NAME``
(``experiment1`` to ``experiment3``, ``front_stop``) from any folder.

Every error names the file, the entry and the field (``run.toml: entry
clients[1], field clients[1].priority: ...``) and the run does not start.
"""

from __future__ import annotations

import importlib
import inspect
import sys
import tomllib
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, field_validator
from pydantic.errors import PydanticSchemaGenerationError, PydanticUserError

from ..commands import Priority
from ..description import DescriptionError, RobotDescription, load_description
from ..errors import CommandingSensorsError, explain
from ..frames import Reactor
from ..sim import World, WorldError
from .runner import (
    Experiment,
    OutputError,
    Parser,
    RunResult,
    add_run_options,
    default_model,
    execute,
    parse_robot,
    plan_outputs,
)

__all__ = [
    "ClientSpec",
    "Outputs",
    "RunFile",
    "RunFileError",
    "client_from_words",
    "load_run_file",
    "load_world",
    "main",
    "make_client",
]

EXPERIMENTS = "commanding_sensors.examples"
"""Where the shipped experiments live (``experiment = "experiment1"``)."""
SHIPPED = Path(__file__).resolve().parent.parent / "examples" / "runs"
"""The shipped run files: ``run experiment1`` runs ``SHIPPED/experiment1.toml``."""


class RunFileError(CommandingSensorsError, ValueError):
    """A run file, or a ``--client``, that cannot be run: names the file (or the
    option), the entry and the field."""


class ClientSpec(BaseModel):
    """One ``[[clients]]`` entry."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    client: str = Field(pattern=r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")
    """``MODULE:NAME`` of a class or a factory that makes the client"""
    priority: Priority | None = None
    params: dict[str, Any] = Field(default_factory=dict)


class Outputs(BaseModel):
    """The ``[outputs]`` table: paths relative to where the run is started."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    trace: str | None = None
    plot: str | None = None
    folder: str = "out"


class RunFile(BaseModel):
    """A run file's contents (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    world: str = Field(min_length=1)
    experiment: str | None = None
    robot: str = "sim"
    model: str | None = None
    """the robot's description: ``labmate``, ``p3dx`` or a TOML file (default:
    ``p3dx`` on a Pioneer, else ``labmate``)"""
    duration: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None
    seed: Annotated[int, Field(ge=0, strict=True)] = 1
    noise: bool = True
    realtime: bool = False
    quiet: bool = False
    clients: list[ClientSpec] = Field(default_factory=list)
    outputs: Outputs = Field(default_factory=Outputs)

    @field_validator("robot")
    @classmethod
    def _robot(cls, value: str) -> str:
        parse_robot(value)  # its ValueError names the choices
        return value

    @field_validator("model")
    @classmethod
    def _model(cls, value: str | None) -> str | None:
        if value is not None:
            load_description(value)  # its DescriptionError (a ValueError) names the field
        return value

    def description(self) -> RobotDescription:
        """The described robot this run file drives."""
        return load_description(self.model or default_model(self.robot))


def read_toml_file(path: Path) -> dict[str, Any]:
    """A TOML file's contents; whatever keeps it from being read raises
    :class:`RunFileError` naming the file."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise RunFileError(f"{path}: cannot read: {error.strerror}") from None
    except UnicodeDecodeError as error:
        raise RunFileError(f"{path}: not UTF-8 text (byte {error.start})") from None
    except tomllib.TOMLDecodeError as error:
        raise RunFileError(f"{path}: not valid TOML: {error}") from None
    except RecursionError:
        raise RunFileError(f"{path}: not valid TOML: nested too deeply") from None


def load_world(path: str | Path) -> World:
    """A world file, read here so that a file that is not UTF-8 text, or nested
    too deeply, is named in the error too; raises :class:`RunFileError` or
    :class:`~commanding_sensors.sim.WorldError`."""
    path = Path(path)
    return World.from_dict(read_toml_file(path), source=str(path))


def load_run_file(path: str | Path) -> RunFile:
    """Read and validate a run file; raises :class:`RunFileError`."""
    path = Path(path)
    data = read_toml_file(path)
    try:
        return RunFile.model_validate(data)
    except ValidationError as error:
        raise RunFileError(explain(str(path), error, whole_path=True)) from None


def _resolve(target: str, source: str, search: Path | None = None) -> Any:
    """The object ``MODULE:NAME`` names (``NAME`` may be dotted)."""
    module_name, _, attribute = target.partition(":")
    if not module_name or not attribute:
        raise RunFileError(f"{source}: {target!r} is not MODULE:NAME")
    if search is not None and str(search) not in sys.path:
        sys.path.insert(0, str(search))
    try:
        found: Any = importlib.import_module(module_name)
    except ImportError as error:
        raise RunFileError(f"{source}: cannot import {module_name}: {error}") from None
    for part in attribute.split("."):
        try:
            found = getattr(found, part)
        except AttributeError:
            raise RunFileError(f"{source}: {module_name} has no {attribute}") from None
    return found


def _coerce(factory: Callable[..., Any], name: str, value: Any) -> Any:
    """``value`` validated against the annotation of ``factory``'s parameter
    ``name`` (unchanged when it has none that pydantic can check)."""
    init = factory.__init__ if inspect.isclass(factory) else factory
    try:
        hint = typing.get_type_hints(init).get(name)
    except Exception:  # an annotation that does not resolve: take the value as it is
        return value
    if hint is None:
        return value
    try:
        adapter: TypeAdapter[Any] = TypeAdapter(hint)
    except (PydanticSchemaGenerationError, PydanticUserError):
        try:
            adapter = TypeAdapter(hint, config=ConfigDict(arbitrary_types_allowed=True))
        except (PydanticSchemaGenerationError, PydanticUserError):
            return value
    return adapter.validate_python(value)


def make_client(
    target: str,
    params: dict[str, Any],
    world: World | None,
    source: str,
    search: Path | None = None,
    description: RobotDescription | None = None,
) -> Reactor:
    """Call ``MODULE:NAME`` with ``params`` (validated, see :func:`_coerce`), and
    ``world`` and ``description`` (the robot's) if it takes them; check that what
    it made is a client."""
    factory = _resolve(target, source, search)
    if not callable(factory):
        raise RunFileError(f"{source}: {target} is not a class or a function")
    signature = inspect.signature(factory)
    takes_any = any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values())
    kwargs: dict[str, Any] = {}
    for name, value in params.items():
        if name not in signature.parameters and not takes_any:
            takes = ", ".join(signature.parameters) or "nothing"
            raise RunFileError(f"{source}: field params.{name}: {target} takes {takes}")
        try:
            kwargs[name] = _coerce(factory, name, value)
        except ValidationError as error:
            first = error.errors()[0]
            raise RunFileError(
                f"{source}: field params.{name}: {first['msg']} (got {value!r})"
            ) from None
    if "world" in signature.parameters and "world" not in kwargs:
        if world is None:
            raise RunFileError(f"{source}: {target} needs a world")
        kwargs["world"] = world
    if "description" in signature.parameters and "description" not in kwargs:
        if description is not None:
            kwargs["description"] = description
    try:
        client = factory(**kwargs)
    except (TypeError, ValueError) as error:
        raise RunFileError(f"{source}: {target}: {error}") from None
    if not (
        callable(getattr(client, "react", None))
        and isinstance(getattr(client, "name", None), str)
        and isinstance(getattr(client, "priority", None), int)
    ):
        raise RunFileError(
            f"{source}: {target} did not make a client (one needs a name, a priority "
            "and react(frame))"
        )
    return typing.cast(Reactor, client)


def _value(text: str) -> Any:
    """A ``KEY=VALUE`` value: a TOML value (``0.5``, ``true``, ``[1, 2]``,
    ``'text'``), else the text itself."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def client_from_words(
    words: Sequence[str], world: World | None, description: RobotDescription | None = None
) -> tuple[Reactor, int | None]:
    """``--client MODULE:CLASS[:PRIORITY] KEY=VALUE ...`` as a client and its
    priority (``None``: its own); raises :class:`RunFileError`."""
    spec, *pairs = words
    source = f"--client {spec}"
    target, priority = spec, None
    head, _, last = spec.rpartition(":")
    if head and ":" in head:
        if not last.isdigit():
            raise RunFileError(f"{source}: the priority {last!r} is not a whole number")
        target = head
        try:
            priority = TypeAdapter(Priority).validate_python(int(last))
        except ValidationError as error:
            raise RunFileError(f"{source}: priority: {error.errors()[0]['msg']}") from None
    params: dict[str, Any] = {}
    for pair in pairs:
        key, equals, text = pair.partition("=")
        if not equals or not key.isidentifier():
            raise RunFileError(f"{source}: {pair!r} is not KEY=VALUE")
        params[key] = _value(text)
    # a client given on the command line may live where one runs
    return make_client(target, params, world, source, Path.cwd(), description), priority


def experiment_named(name: str, source: str) -> Experiment:
    """A shipped experiment (``experiment1``) or ``MODULE:NAME`` of an Experiment."""
    if ":" in name:
        found = _resolve(name, source)
    else:
        found = _resolve(f"{EXPERIMENTS}.{name}:EXPERIMENT", source)
    if not isinstance(found, Experiment):
        raise RunFileError(f"{source}: field experiment: {name} is not an Experiment")
    return found


def _no_collision(result: RunResult) -> list[str]:
    return [f"{result.collisions} collisions"] if result.collisions else []


def plan(
    path: Path, spec: RunFile
) -> tuple[Experiment, World | None, list[tuple[Reactor, int | None]]]:
    """The experiment a run file describes, the world to give :func:`run` (``None``:
    the experiment's own) and the clients it adds; raises :class:`RunFileError`
    or :class:`~commanding_sensors.sim.WorldError`."""
    folder = path.parent
    world_path = (folder / spec.world).resolve()
    world = load_world(world_path)
    base = None
    if spec.experiment is not None:
        base = experiment_named(spec.experiment, f"{path}: field experiment")
    made: list[tuple[Reactor, int | None]] = []
    for i, entry in enumerate(spec.clients):
        source = f"{path}: entry clients[{i}]"
        client = make_client(
            entry.client, dict(entry.params), world, source, folder, spec.description()
        )
        made.append((client, entry.priority))
    if base is None and not made:
        raise RunFileError(f"{path}: field clients: none (and no experiment to take them from)")
    own_world = base is not None and base.world.resolve() == world_path
    experiment = Experiment(
        name=path.stem,
        title=base.title if base is not None else f"the run file {path.name}",
        world=world_path,
        clients=(lambda w: []) if made or base is None else base.clients,
        duration=spec.duration or (base.duration if base is not None else 120.0),
        check=base.check if base is not None and own_world else _no_collision,
        finished=base.finished if base is not None else None,
        start_jitter=base.start_jitter if base is not None else Experiment.start_jitter,
    )
    return experiment, (None if own_world or base is None else world), made


def main(argv: Sequence[str] | None = None, prog: str = "python -m commanding_sensors run") -> int:
    """``run RUN.toml [options]``: the options given override the file's."""
    parser = Parser(prog=prog, description="Run what a run file declares.")
    parser.add_argument(
        "runfile", type=Path, help="a run file (TOML), or the name of a shipped one (experiment1)"
    )
    add_run_options(parser, None)
    args = parser.parse_args(argv)
    path: Path = args.runfile
    shipped = SHIPPED / f"{path}.toml"
    if not path.exists() and path.name == str(path) and not path.suffix and shipped.is_file():
        path = shipped
    try:
        spec = load_run_file(path)
        experiment, world, extra = plan(path, spec)
        outputs = spec.outputs
        seed = spec.seed if args.seed is None else args.seed
        trace_path, plot_path = plan_outputs(
            args.trace or (Path(outputs.trace) if outputs.trace else None),
            args.plot or (Path(outputs.plot) if outputs.plot else None),
            args.out if args.out != Path("out") else Path(outputs.folder),
            f"{path.stem}-seed{seed}",
            [path, experiment.world],
        )
    except (RunFileError, WorldError, OutputError, DescriptionError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    return execute(
        experiment,
        trace_path=trace_path,
        plot_path=plot_path,
        seed=seed,
        duration=args.duration or spec.duration,
        robot=args.robot or spec.robot,
        model=args.model or spec.model,
        realtime=args.realtime or spec.realtime,
        sonar_noise=spec.noise and not args.no_noise,
        quiet=args.quiet or spec.quiet,
        world=world,
        extra=extra,
        live_port=args.live_port if args.live else None,
    )
