"""The ``bccmesh`` command line (docs/design.md §5).

``bccmesh mesh INPUT -o OUT [--format F] [--stats S.json] [options]``: every field of
``mesher.options.MeshOptions`` is an option (``h_max`` -> ``--h-max``), generated from the model
so that the CLI, the Python API and the HTTP ``options`` never drift apart.
``bccmesh stats MESH [--plot PNG]`` prints the statistics JSON of any mesh file meshio reads.
Other subcommands are plug-ins: entry points in the group ``bccmesh.commands``, each a function
``register(subparsers)`` that adds a sub-parser and sets its ``func(args) -> int``.

Errors are one line on stderr (``bccmesh: error: <file>: <field>: <what>``), exit code 2 for
bad input, 1 for anything else, 130 when interrupted; never a traceback (set BCCMESH_DEBUG=1 to
see one).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import typing
import warnings
from pathlib import Path

from .errors import Canceled, InputError, LimitError, MesherError
from . import options as options_model
from .options import MeshOptions

PROG = "bccmesh"
EXIT_INPUT, EXIT_FAIL, EXIT_INTERRUPTED = 2, 1, 130


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors are one line, like every other error."""

    def error(self, message):  # noqa: D102
        raise InputError(message, source="usage")


# --- options generated from the model --------------------------------------------------------

def _unwrap_optional(tp):
    if typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
        return typing.Union[tuple(args)]
    return tp


def _number_or(literals):
    def parse(text: str):
        if text in literals:
            return text
        try:
            return float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a number or one of {', '.join(literals)}, got {text!r}") from None
    parse.__name__ = "number or " + "/".join(literals)
    return parse


def _int_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.replace(" ", "").split(",") if x != ""]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers separated by commas, got {text!r}") from None


_int_list.__name__ = "comma-separated integers"


#: names of the components of tuple options in --help (others are numbered)
METAVARS = {"interval": ("LO", "HI"), "spacing": ("SX", "SY", "SZ"), "origin": ("OX", "OY", "OZ"),
            "shape": ("Z", "Y", "X"), "crop": ("Z0", "Z1", "Y0", "Y1", "X0", "X1")}


#: options of several forms, taken as text (and words) for pydantic's validators to parse
TEXT_FORMS = {"material": (None, "inside|outside|both|all|A,B,..."),
              "region_names": ("+", "INSIDE OUTSIDE|LABEL=NAME,..."),
              "phases": (None, "T1,T2,...|multiotsu:K")}


def _option_kwargs(name: str, field) -> dict:
    tp = _unwrap_optional(field.annotation)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    kw: dict = {"dest": name, "default": argparse.SUPPRESS,
                "help": (field.description or "").replace("%", "%%")}
    if field.default is not None and not isinstance(field.default, bool):
        kw["help"] += f" [default: {field.default}]"
    if name in TEXT_FORMS:
        nargs, kw["metavar"] = TEXT_FORMS[name]
        kw["type"] = str
        if nargs:
            kw["nargs"] = nargs
    elif tp is bool:
        kw["action"] = argparse.BooleanOptionalAction
    elif origin is typing.Literal:
        kw["choices"] = list(args)
    elif origin is typing.Union:  # e.g. threshold: number or "otsu"
        literals = [a for u in args if typing.get_origin(u) is typing.Literal for a in typing.get_args(u)]
        kw["type"] = _number_or(literals)
        kw["metavar"] = "NUMBER|" + "|".join(literals)
    elif origin is tuple:
        kw["nargs"] = len(args)
        kw["type"] = args[0]
        kw["metavar"] = METAVARS.get(name) or tuple(f"{name.upper()}{i}" for i in range(len(args)))
    elif origin is list:
        kw["type"] = _int_list
        kw["metavar"] = "A,B,..."
    elif tp in (int, float, str):
        kw["type"] = tp
    else:  # a new kind of field: take it as text and let pydantic validate it
        kw["type"] = str
    return kw


def add_mesh_options(parser: argparse.ArgumentParser) -> None:
    """One CLI option per MeshOptions field, grouped under 'mesh options'."""
    group = parser.add_argument_group("mesh options (see docs/outputs.md and mesher/options.py)")
    for name, field in MeshOptions.model_fields.items():
        group.add_argument("--" + name.replace("_", "-"), **_option_kwargs(name, field))


def options_from_args(args: argparse.Namespace) -> MeshOptions:
    given = {k: getattr(args, k) for k in MeshOptions.model_fields if hasattr(args, k)}
    return validate_options(given)


def validate_options(given: dict) -> MeshOptions:
    """``mesher.options.validate_options``, its error naming the command-line flag."""
    try:
        return options_model.validate_options(given)
    except options_model.OptionsError as exc:
        loc = [str(x) for x in exc.errors[0].get("loc", ()) if not str(x).isdigit()]
        field = "--" + loc[0].replace("_", "-") if loc else None
        raise InputError(exc.detail, field=field, source="options") from None


# --- progress ----------------------------------------------------------------------------

class _ProgressBar:
    """A rich progress bar (stage, fraction) on a terminal; nothing on a pipe. The clock is the
    whole run's: rich's own elapsed column stops for good when a task first reaches 100 %,
    which the first stage does."""

    def __init__(self, enabled: bool, console=None):
        self.enabled = enabled
        self.console = console
        self._progress = None
        self._task = None
        self._stage = None
        self._t0 = time.monotonic()

    def __enter__(self):
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn
            from rich.text import Text

            bar = self

            class RunElapsed(TextColumn):
                def render(self, task):
                    s = int(time.monotonic() - bar._t0)
                    return Text(f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}",
                                style="progress.elapsed")

            self._t0 = time.monotonic()
            self._progress = Progress(TextColumn("{task.description:<12}"), BarColumn(),
                                      TaskProgressColumn(), RunElapsed(""),
                                      console=self.console or Console(stderr=True),
                                      transient=True)
            self._progress.__enter__()
            self._task = self._progress.add_task("start", total=1.0)
        return self

    def __call__(self, stage: str, fraction: float) -> bool:
        if self._progress is not None:
            stage = str(stage)
            self._progress.update(self._task, description=stage,
                                  completed=max(0.0, min(1.0, float(fraction))))
            if stage != self._stage:  # show every stage, however short
                self._stage = stage
                self._progress.refresh()
        return True

    def __exit__(self, *exc):
        if self._progress is not None:
            self._progress.__exit__(*exc)
        return False


# --- subcommands -------------------------------------------------------------------------

def _write_json(path: Path, data: dict) -> None:
    from .pipeline import write_json

    write_json(path, data)


def cmd_mesh(args) -> int:
    from .io.writers import format_for
    from .pipeline import MeshOutput, mesh_file

    options = options_from_args(args)
    inp, out = Path(args.input), Path(args.output)
    fmt = format_for(out, args.format)  # refuse an unknown format before meshing
    for target in [out] + ([Path(args.stats)] if args.stats else []):
        if not target.parent.is_dir():
            raise InputError("the output folder does not exist", source=str(target))
    with _ProgressBar(sys.stderr.isatty() and not args.quiet) as bar:
        run = mesh_file(inp, [MeshOutput(out, fmt)], options,
                        stats_path=Path(args.stats) if args.stats else None, progress=bar)
    if not args.quiet:
        mesh, q = run.mesh, (run.stats["quality"]["mean"] if run.stats else None)
        line = f"{', '.join(str(f) for f in run.files)}: {mesh.n_tets} tets, {mesh.n_points} nodes"
        print(line + (f", mean q {q:.3f}" if q is not None else ""))
    return 0


def cmd_stats(args) -> int:
    from .stats import compute_stats, plot_histograms, read_mesh

    mesh = read_mesh(args.mesh)
    stats = compute_stats(mesh)
    text = json.dumps(stats, indent=2)
    if args.output:
        _write_json(Path(args.output), stats)
    else:
        print(text)
    if args.plot:
        plot_histograms(stats, args.plot)
    return 0


#: subcommands of this module; plug-ins (which import the service and the workers) are not
#: loaded to run them
BUILTIN_COMMANDS = ("mesh", "stats")


def build_parser(plugins: bool = True) -> argparse.ArgumentParser:
    from . import __version__

    parser = _Parser(prog=PROG, description="Tetrahedral meshes of voxel volumes and CSG shapes.")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("mesh", help="mesh a volume file or a CSG .json",
                       description="Mesh INPUT (a volume file or a CSG .json spec) into OUT.")
    p.add_argument("input", metavar="INPUT")
    from .io.writers import writers

    p.add_argument("-o", "--output", metavar="OUT", required=True,
                   help="mesh file (a case folder for foam); the format follows the extension "
                   "(.msh is Gmsh 4.1, .vtu, .xdmf, .inp) unless --format says otherwise")
    p.add_argument("--format", choices=list(writers()), default=None,
                   help="; ".join(f"{w.name}: {w.description}" for w in writers().values()))
    p.add_argument("--stats", metavar="S.json", help="also write the statistics JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary line")
    add_mesh_options(p)
    p.set_defaults(func=cmd_mesh)

    p = sub.add_parser("stats", help="statistics JSON of any mesh file",
                       description="Print the statistics JSON (docs/design.md §4) of any mesh file meshio reads.")
    p.add_argument("mesh", metavar="MESH")
    p.add_argument("-o", "--output", metavar="S.json", help="write the JSON here instead of stdout")
    p.add_argument("--plot", metavar="PNG", help="write the histograms of q and D (paper Fig. 12-13)")
    p.set_defaults(func=cmd_stats)

    if plugins:
        _load_plugins(sub)
    return parser


def _load_plugins(sub) -> None:
    from importlib.metadata import entry_points

    for ep in entry_points(group="bccmesh.commands"):
        try:
            ep.load()(sub)
        except ModuleNotFoundError as exc:
            # installed without the extras this command needs (pip install bccmesh): say so when
            # the command is run, not on every other command
            _register_missing_extra(sub, ep.name, exc.name)
        except Exception as exc:  # a broken plug-in must not break meshing
            if os.environ.get("BCCMESH_DEBUG"):
                raise
            print(f"{PROG}: warning: plug-in {ep.name!r} not loaded: {exc}", file=sys.stderr)


def _needs_extra(command: str, module: str | None) -> str:
    return (f"'{command}' needs the service extras ({module} is not installed): "
            "pip install 'bccmesh[service]'")


def _register_missing_extra(sub, command: str, module: str | None) -> None:
    def needs_extra(args) -> int:
        return _fail(_needs_extra(command, module), EXIT_INPUT)

    p = sub.add_parser(command, help="(needs: pip install 'bccmesh[service]')", add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=needs_extra)


def _fail(message: str, code: int) -> int:
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
    return code


def main(argv: list[str] | None = None) -> int:
    debug = bool(os.environ.get("BCCMESH_DEBUG"))
    if not debug:
        # Import-time notices of the extension are not the user's business on a command line.
        warnings.filterwarnings("ignore", message="nanobind: ", category=RuntimeWarning)
    try:
        given = sys.argv[1:] if argv is None else list(argv)
        parser = build_parser(plugins=not (given and given[0] in BUILTIN_COMMANDS))
        args = parser.parse_args(given)
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return EXIT_INPUT
        return int(args.func(args) or 0)
    except LimitError as exc:  # the limit by the name the user sets or meets it
        if debug:
            raise
        return _fail(f"{exc} (limit {exc.limit})", EXIT_INPUT)
    except InputError as exc:
        if debug:
            raise
        return _fail(str(exc), EXIT_INPUT)
    except Canceled:
        return _fail("canceled", EXIT_INTERRUPTED)
    except KeyboardInterrupt:
        return _fail("interrupted", EXIT_INTERRUPTED)
    except BrokenPipeError:  # e.g. `bccmesh stats m.msh | head`: the reader went away
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_FAIL
    except MesherError as exc:
        if debug:
            raise
        return _fail(str(exc), EXIT_FAIL)
    except OSError as exc:  # e.g. a full disk or a read-only folder while writing
        if debug:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        return _fail(f"{where}{exc.strerror or exc}", EXIT_FAIL)
    except ModuleNotFoundError as exc:
        if debug:
            raise
        if given and given[0] not in BUILTIN_COMMANDS:  # a plug-in run without its extras
            return _fail(_needs_extra(given[0], exc.name), EXIT_INPUT)
        return _fail(f"internal error: {type(exc).__name__}: {exc}", EXIT_FAIL)
    except Exception as exc:
        if debug:
            raise
        return _fail(f"internal error: {type(exc).__name__}: {exc}", EXIT_FAIL)


if __name__ == "__main__":
    sys.exit(main())
