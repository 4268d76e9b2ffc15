"""The ``eltrack`` command line: reproduce the paper, run any scenario, list scenarios."""

from __future__ import annotations

import difflib
import gc
import hashlib
import json
import re
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeRemainingColumn
from rich.table import Table

from . import __version__

# The simulation's modules (numba, xarray) are imported by the commands that use them: the
# command line starts in 0.2 s, and ``campaign`` starts its workers' fork server before
# importing them (docs/design.md).
if TYPE_CHECKING:
    from .scenario import Scenario

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
    help="Robust adaptive NN backstepping tracking control of Euler-Lagrange systems.",
)
console = Console()
err_console = Console(stderr=True)

EXIT_BAD_INPUT = 2

# Options shared by the commands that take a scenario.
ScenarioArgument = Annotated[
    str,
    typer.Argument(
        help="A TOML file, a built-in scenario name, or a results.nc to run its scenario again."
    ),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a value: KEY=VALUE, KEY dotted (repeatable)."),
]
EXIT_STOPPED = 1
EXIT_INTERRUPTED = 130  # as the shell reports a command ended by SIGINT


# Set by main(): the process is the command's own, not a program that calls app() itself.
_OWN_PROCESS = False


def _imported() -> None:
    # Called by a command once it has imported what it uses. In the command's own process
    # the modules' objects (a few hundred thousand: numba's, xarray's, pydantic's) live until
    # it ends, so they are left out of the garbage collector's sweeps, each of which walked
    # them all (0.1 s apiece, several per command). A program calling app() keeps its own
    # collector as it is.
    if _OWN_PROCESS:
        gc.freeze()


def _show_version(value: bool) -> None:
    if value:
        console.print(f"eltrack {__version__}", highlight=False)
        raise typer.Exit()


def _warning_line(message: Warning | str, category: type[Warning], *_: Any) -> str:
    # A warning of eltrack's says what it found; the file and line that raised it are not the
    # user's business on the command line.
    if category.__module__.startswith("eltrack."):
        return f"warning: {message}\n"
    return _python_warning_line(message, category, *_)


_python_warning_line = warnings.formatwarning


@app.callback()
def _options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_show_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Robust adaptive NN backstepping tracking control of Euler-Lagrange systems."""
    warnings.formatwarning = _warning_line  # type: ignore[assignment]


def _load(source: str, overrides: dict[str, Any]) -> Scenario:
    """The scenario a command's argument names, with ``--set`` overrides applied.

    A ``.nc`` file is a result: its scenario (the TOML text in its attributes) is run again,
    which reproduces the run bit for bit on the same machine. A bare name that is neither a
    file nor a built-in scenario is refused with the built-in names closest to it.

    Raises
    ------
    ScenarioError
        As :func:`eltrack.load_scenario`; also for a result that cannot be read or carries no
        scenario.
    """
    from .scenario import ScenarioError, builtin_scenarios, load_scenario

    path = Path(source)
    if path.suffix == ".nc":
        return _scenario_of_result(path, overrides)
    bare = not path.suffix and path.name == source and not path.exists()
    if bare:
        names = list(builtin_scenarios())
        if source not in names:
            close = difflib.get_close_matches(source, names, n=3, cutoff=0.6)
            hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
            raise ScenarioError(
                f"{source}: no such file or built-in scenario{hint} (built-in: {', '.join(names)})"
            )
    return load_scenario(source, overrides)


def _scenario_of_result(path: Path, overrides: dict[str, Any]) -> Scenario:
    from pydantic import ValidationError

    from .plants.base import searched
    from .result import load_dataset
    from .scenario import Scenario, ScenarioError, parse_toml

    if not path.is_file():
        raise ScenarioError(f"{path}: file not found: {searched(path)}")
    try:
        attrs = load_dataset(path).attrs
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"{path}: not a result eltrack can read ({exc})") from None
    text = attrs.get("scenario")
    if not text:
        raise ScenarioError(
            f"{path}: the result carries no scenario (it was simulated from objects, not run "
            "from a scenario), so there is nothing to run again"
        )
    data = parse_toml(str(text), f"{path} (its scenario)")
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        # Written by an eltrack whose scenarios had other keys or rules.
        raise ScenarioError(f"{path}: its scenario is not valid here: {exc}") from None
    return scenario.with_overrides(overrides) if overrides else scenario


def _fail(message: str) -> typer.Exit:
    # Escaped: messages quote user input and library text, where "[j]" is not rich markup.
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    return typer.Exit(EXIT_BAD_INPUT)


def _default_folder(parent: Path, name: str, overrides: dict[str, Any]) -> Path:
    """``parent/name``, or, with ``--set`` values, a folder that names them.

    A run with overrides is another run: in the scenario's own folder it would replace what
    ``reproduce`` (or the same command without them) wrote there. The folder is
    ``name_<key>=<value>...`` by each key's last part (``paper_usv_sigma=0.1``); a name longer
    than 100 characters ends in a hash of the overrides instead.
    """
    shown = {k: v for k, v in overrides.items() if k != "name"}
    if not shown:
        return parent / name
    parts = [f"{key.rsplit('.', 1)[-1]}={_plain(value)}" for key, value in shown.items()]
    folder = "_".join([name, *parts])
    if len(folder) > 100:
        digest = hashlib.sha1(json.dumps(shown, sort_keys=True, default=str).encode()).hexdigest()
        folder = f"{folder[:80]}_{digest[:8]}"
    return parent / folder


def _plain(value: Any) -> str:
    if isinstance(value, list):
        return ",".join(_plain(v) for v in value)
    if isinstance(value, bool):
        return str(value).lower()
    # Characters a folder name carries on every system; anything else becomes "-".
    return re.sub(r"[^\w.+-]", "-", f"{value:g}" if isinstance(value, float) else str(value))


def _figures_written(paths: list[Path]) -> str:
    # A run that stopped before its first sample has nothing to draw: say so, rather than
    # name figures that are not there.
    if not paths:
        return "no figures (no run has a sample to draw)"
    return f"{len({p.stem for p in paths})} figures (PNG and SVG)"


def _folder(value: str | Path) -> Path:
    """Parse an ``--out`` value: an empty one (an unset shell variable, say) is refused,
    where it would otherwise mean the working directory and fill it with results."""
    if not str(value).strip():
        raise typer.BadParameter("an empty folder name (give '.' for the working directory)")
    return Path(value)


def _writable_folder(out: Path) -> None:
    """Fail before simulating, not after, when the output folder cannot be written."""
    from .atomic import check_writable

    try:
        check_writable(out)
    except OSError as exc:
        raise _fail(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


@contextmanager
def _writing(out: Path) -> Iterator[None]:
    """A write that fails (a full disk) ends the command with one line, not a traceback.

    Every file goes through a temporary name, so what was written before is whole and the
    file that failed is absent. Exit 1: the results are not all there.
    """
    try:
        yield
    except OSError as exc:
        from .report import INCOMPLETE

        marker = out / INCOMPLETE
        # A run's folder says it is incomplete (compare's and sweep's files are not marked).
        note = f"; {marker} marks the folder incomplete" if marker.is_file() else ""
        err_console.print(
            f"[bold red]error:[/] writing into {escape(str(out))}: {escape(str(exc))} (the "
            f"files written before are whole; the one that failed is not there{escape(note)})",
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(EXIT_STOPPED) from None


def _interrupted(where: str, kept: str) -> typer.Exit:
    # Ctrl-C while runs stepped: what they had done is written by then (a second Ctrl-C while
    # writing ends the command; each file is whole or absent).
    # Soft-wrapped, like every error: a path broken at the terminal's edge cannot be copied.
    err_console.print(
        f"[bold yellow]interrupted[/] {escape(where)}: {kept}", highlight=False, soft_wrap=True
    )
    return typer.Exit(EXIT_INTERRUPTED)


def _execute(scenario: Scenario, out: Path, figures: bool = True) -> None:
    from .experiment import run_scenario
    from .interrupts import Interrupted, kept_on_interrupt
    from .report import INCOMPLETE, metrics_table, write_run_folder
    from .scenario import ScenarioError

    _imported()
    try:
        scenario.build()
    except (ScenarioError, ValueError, FileNotFoundError) as exc:
        raise _fail(str(exc)) from None
    _writable_folder(out)
    console.print(
        f"[bold]{escape(scenario.name)}[/]: {escape(scenario.description or '')}  "
        f"(T = {scenario.simulation.horizon:g} s, dt = {scenario.simulation.dt:g} s)",
        highlight=False,
    )
    start = time.perf_counter()
    # What a Ctrl-C that ends the command interrupted: the kernel's compilation (before the
    # first stretch of steps reports), the steps (a second Ctrl-C: the first stops the run
    # and its files are written), or the write.
    phase = "compiling"
    try:
        with Progress(
            SpinnerColumn(),
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.percentage:>5.1f}%"),
            TimeRemainingColumn(),
            console=console,
            transient=True,
        ) as progress:
            task = progress.add_task("compiling the closed loop", total=1.0)

            def update(fraction: float) -> None:
                nonlocal phase
                phase = "simulating"
                progress.update(task, completed=fraction, description="simulating")

            ds, stop = kept_on_interrupt(run_scenario, scenario, progress=update)
            phase = "writing"
            progress.update(task, description="writing results")
            with _writing(out):
                metrics, drawn = write_run_folder(ds, out, figures)
    except KeyboardInterrupt as exc:
        if phase == "writing":
            kept = "" if not isinstance(exc, Interrupted) else " before its next file"
            raise _interrupted(
                f"while writing {out}{kept}",
                f"the folder is incomplete ({escape(str(out / INCOMPLETE))} says so, and it "
                "has no metrics.json); run the same command again to replace it",
            ) from None
        if phase == "compiling":
            raise _interrupted(
                "while the closed loop was being compiled", "nothing was simulated or written"
            ) from None
        raise _interrupted(
            "again during the simulation", "it stopped at once, and nothing was written"
        ) from None
    total = time.perf_counter() - start
    console.print(metrics_table(metrics, title=f"{scenario.name}: metrics"))
    console.print(
        f"wrote {escape(str(out))}/results.nc, metrics.json and "
        f"{_figures_written(drawn) if figures else 'no figures (--no-figures)'}  "
        f"(simulation {metrics['sim_wall_s']:.2f} s for {metrics['n_steps']} steps, "
        f"compile {ds.attrs['compile_s']:.1f} s, total {total:.1f} s)",
        highlight=False,
    )
    if stop is not None:
        # Ten digits, as the status: 2799.999 s, not 2800 s.
        where = f"at t = {ds.attrs['stop_time']:.10g} s of {ds.attrs['horizon']:.10g} s"
        raise _interrupted(where, "the files above hold the run up to there")
    if metrics["status"] != "ok":
        err_console.print(f"[bold yellow]run {escape(metrics['status'])}[/]", highlight=False)
        raise typer.Exit(EXIT_STOPPED)


@app.command()
def reproduce(
    out: Annotated[Path, typer.Option(parser=_folder, help="Output folder.")] = Path(
        "out/paper_usv"
    ),
) -> None:
    """Run the paper's experiment (Section 4) and write its figures, data and metrics."""
    from .scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario("paper_usv")
    except ScenarioError as exc:
        raise _fail(str(exc)) from None
    _execute(scenario, out)


@app.command()
def run(
    scenario: ScenarioArgument,
    out: Annotated[
        Path | None,
        typer.Option(
            parser=_folder,
            help="Output folder (default out/<name>, with --set values in its name).",
        ),
    ] = None,
    set_: SetOption = None,
    figures: Annotated[
        bool,
        typer.Option(
            "--figures/--no-figures",
            help="Draw the figures (the data and metrics are written either way).",
        ),
    ] = True,
) -> None:
    """Run a scenario and write results.nc, metrics.json and figures."""
    from .scenario import ScenarioError, parse_overrides

    try:
        overrides = parse_overrides(set_ or [])
        sc = _load(scenario, overrides)
    except ScenarioError as exc:
        raise _fail(str(exc)) from None
    _execute(sc, out or _default_folder(Path("out"), sc.name, overrides), figures)


@app.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    from .scenario import builtin_scenarios

    table = Table(show_header=True, header_style="bold")
    table.add_column("name")
    table.add_column("description")
    for name, desc in builtin_scenarios().items():
        table.add_row(name, escape(desc))
    console.print(table)


@app.command()
def campaign(
    spec: Annotated[Path, typer.Argument(help="The campaign spec (TOML).")],
    out: Annotated[
        Path, typer.Option(parser=_folder, help="Campaign folder; rerun the command to resume.")
    ],
    runs: Annotated[int | None, typer.Option(help="Override the spec's number of runs.")] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="Override a base-scenario value: KEY=VALUE (repeatable)."),
    ] = None,
    workers: Annotated[
        int | None, typer.Option(help="Local worker processes (default: one per core).")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="Address of a running Dask scheduler (tcp://host:8786).")
    ] = None,
    chunk_size: Annotated[
        int | None, typer.Option(help="Largest number of runs per chunk.")
    ] = None,
    threads: Annotated[
        int | None,
        typer.Option(help="Threads per chunk (default: cores / local workers)."),
    ] = None,
) -> None:
    """Run a campaign of many runs (Monte Carlo, sweeps) on Dask; resumable."""
    if scheduler is None:
        from .campaign.forkserver import start_forkserver

        # First: the fork server imports what the workers need while this process imports
        # the same for itself.
        start_forkserver()
    try:
        from .campaign.cli import run_campaign_command
    except KeyboardInterrupt:
        raise typer.Exit(_interrupted_before_start()) from None

    _imported()

    code = run_campaign_command(
        spec, out, runs, set_ or [], workers, scheduler, chunk_size, threads, console, err_console
    )
    if code:
        raise typer.Exit(code)


def _interrupted_before_start() -> int:
    # Ctrl-C before the campaign's own handler is in place (imports, reading the spec):
    # nothing ran and nothing was written.
    err_console.print(
        "[bold yellow]interrupted[/] before the campaign started: nothing was run",
        highlight=False,
    )
    return EXIT_INTERRUPTED


def _run_and_write(
    folder: Path, run: Callable[..., Any], describe: Callable[[Any], str]
) -> tuple[Any, Any, list[Path]]:
    """``run(progress=...)`` under a progress bar, then its result written into ``folder``.

    Returns ``(result, stop, written)``: ``stop`` is the Interrupted that ended the runs
    early, or None; the result then holds the runs so far, written as any other.
    ``describe(item)`` labels the bar while ``item`` (a controller, a value) runs.
    """
    from .interrupts import kept_on_interrupt

    with Progress(
        SpinnerColumn(),
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        console=console,
        transient=True,
    ) as progress:
        task = progress.add_task("compiling", total=1.0)

        def update(item: Any, fraction: float) -> None:
            progress.update(task, completed=fraction, description=describe(item))

        result, stop = kept_on_interrupt(run, progress=update)
        progress.update(task, description="writing results")
        with _writing(folder):
            written = result.write(folder)
    return result, stop, written


@app.command()
def compare(
    scenario: ScenarioArgument,
    controllers: Annotated[
        str | None,
        typer.Option(help="Comma-separated controller names (default: every controller)."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            parser=_folder, help="Output folder (default out/compare/<name>, with --set values)."
        ),
    ] = None,
    set_: SetOption = None,
) -> None:
    """Run every controller on one scenario; write comparison.csv/.md and overlay figures."""
    from .scenario import ScenarioError, parse_overrides
    from .studies.compare import compare as run_comparison
    from .studies.compare import comparison_scenarios, parse_controller_names

    _imported()

    try:
        overrides = parse_overrides(set_ or [])
        sc = _load(scenario, overrides)
        names = parse_controller_names(controllers)
        prepared = comparison_scenarios(sc, names)
    except (ScenarioError, ValueError, FileNotFoundError) as exc:
        raise _fail(str(exc)) from None
    folder = out or _default_folder(Path("out") / "compare", sc.name, overrides)
    _writable_folder(folder)
    result, stop, written = _run_and_write(
        folder, partial(run_comparison, sc, names, prepared=prepared), str
    )
    console.print(result.table(console.width))
    console.print(
        f"wrote {escape(str(folder))}/comparison.csv, comparison.md (every metric), "
        "comparison.json and "
        f"{_figures_written([p for p in written if p.suffix in ('.png', '.svg')])}",
        highlight=False,
    )
    if stop is not None:
        raise _interrupted(str(stop), "the files above hold the controllers run so far")


@app.command()
def sweep(
    scenario: ScenarioArgument,
    param: Annotated[str, typer.Option(help="Dotted scenario key, e.g. controller.sigma.")],
    values: Annotated[str, typer.Option(help="Comma-separated values, e.g. 0.05,0.1,0.35.")],
    out: Annotated[
        Path | None,
        typer.Option(
            parser=_folder,
            help="Output folder (default out/sweep/<name>_<param>, with --set values).",
        ),
    ] = None,
    set_: SetOption = None,
) -> None:
    """Run a scenario along one parameter; write sweep.csv/.md and a figure (with eq. 27)."""
    from .scenario import ScenarioError, parse_overrides
    from .studies.sweep import parse_values
    from .studies.sweep import sweep as run_sweep

    _imported()

    try:
        overrides = parse_overrides(set_ or [])
        if param in overrides:
            # Each value of --param would replace it: a --set of it would be silently lost.
            raise ScenarioError(f"--set {param}: the sweep varies this key (--param)")
        sc = _load(scenario, overrides)
        parsed = parse_values(values)
        for value in parsed:
            sc.with_overrides({param: value}, label="--param").build()
    except (ScenarioError, ValueError, FileNotFoundError) as exc:
        raise _fail(str(exc)) from None
    folder = out or _default_folder(Path("out") / "sweep", f"{sc.name}_{param}", overrides)
    _writable_folder(folder)
    result, stop, written = _run_and_write(
        folder, partial(run_sweep, sc, param, parsed), lambda value: f"{param} = {value}"
    )
    console.print(result.table())
    drew = any(p.name == "sweep.png" for p in written)
    figure = "the sweep figure" if drew else "no figure (no run has a sample to draw)"
    console.print(
        f"wrote {escape(str(folder))}/sweep.csv, sweep.md, sweep.json and {figure}",
        highlight=False,
    )
    if stop is not None:
        raise _interrupted(str(stop), "the files above hold the values run so far")


def main() -> None:
    """Entry point of the ``eltrack`` command."""
    global _OWN_PROCESS
    _OWN_PROCESS = True
    try:
        app()
    except KeyboardInterrupt:
        # While typer builds the command from the functions' signatures, before its own
        # handling of Ctrl-C (exit 130) is in place.
        raise SystemExit(EXIT_INTERRUPTED) from None
    finally:
        # The interpreter's last garbage collection walks every object still alive, numba's,
        # xarray's and Dask's included: 0.6-0.9 s after a campaign. Frozen objects are
        # skipped. Every file was closed by then, and what must run at exit runs from atexit.
        gc.freeze()


if __name__ == "__main__":
    main()
