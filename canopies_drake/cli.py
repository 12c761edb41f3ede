"""``canopies-drake``: run scenarios from the command line and read their run folders.

    canopies-drake run SCENARIO [--out DIR] [--name NAME] [--set key.path=value ...]
                       [--meshcat] [--no-recording] [--no-progress]
                       [--hardware [--lcm-url URL]]
    canopies-drake list
    canopies-drake report DIR          (a run folder or a campaign folder)
    canopies-drake diagram SCENARIO [--out FILE.dot] [--depth N] [--set key.path=value ...]
    canopies-drake campaign SPEC --out DIR [--runs N] [--workers N] [--engine local|ray]
                       [--address ADDR] [--keep-runs] [--no-progress]

SCENARIO is a name under ``configs/scenarios/`` (``list`` shows them) or a path to a scenario
YAML file. Every ``--set`` override is YAML (``--set station.time_step=0.001``). Bad input
prints one line naming the file or option, the key and the expected form, and exits with
status 2. A run stopped by Ctrl-C (status 130) or by an error during the simulation (status 1)
still writes its run folder, marked ``interrupted`` in ``summary.json``. ``--hardware`` runs the
controller side against the robot over LCM (the scenario's bus ``lcm_buses.default``, its URL
replaced by ``--lcm-url``) at real time, e.g. against ``python -m
canopies_drake.station.lcm_bridge`` (the simulated robot); a harvest scenario only, with
``perception: scripted``.

``campaign`` runs a campaign spec (a name under ``configs/campaigns/`` or a YAML path; see
:mod:`canopies_drake.campaign`) into DIR: ``results.parquet``, one row per run. Running the same
command again resumes it; Ctrl-C (status 130) keeps every finished run's row. ``report DIR``
on a campaign folder prints its pass rate, the rates per axis bin, the margins, the faults and
the failures with their replay commands (:mod:`canopies_drake.campaign.report`).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from canopies_drake.config import CONFIGS_DIR, ConfigError, add_overrides_argument
from canopies_drake.run_folder import RunFolderError, check_name
from canopies_drake.scenarios import load_scenario

#: Exit status of a run stopped by Ctrl-C (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and status 2, as all bad input is.
    Its subparsers are of this class too (``add_subparsers`` makes them of the parent's)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="canopies-drake", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="simulate a scenario and write a run folder")
    run.add_argument("scenario", help="scenario name (configs/scenarios/NAME.yaml) or YAML path")
    run.add_argument("--out", default="runs", help="parent directory of the run folder")
    run.add_argument("--name", default=None, help="run folder name (default: a timestamp)")
    add_overrides_argument(run)
    run.add_argument(
        "--meshcat",
        action="store_true",
        help="show the run live in Meshcat (paced at real time; prints the viewer's URL)",
    )
    run.add_argument("--no-recording", action="store_true", help="skip recording.html")
    run.add_argument(
        "--hardware",
        action="store_true",
        help="run against the robot over LCM at real time (the LCM bridge or the real one)",
    )
    run.add_argument(
        "--lcm-url", default=None, help="with --hardware: the LCM URL (default: the scenario's)"
    )
    run.add_argument(
        "--no-progress", action="store_true", help="no progress bar (none unless stderr is a tty)"
    )
    commands.add_parser("list", help="list the scenarios under configs/scenarios/")
    report = commands.add_parser(
        "report", help="print a run folder's verdict and figures, or a campaign's statistics"
    )
    report.add_argument(
        "folder", help="a run folder (`canopies-drake run`) or a campaign folder (`campaign`)"
    )
    diagram = commands.add_parser(
        "diagram", help="write the harvest diagram's Graphviz (Figure 2 of the paper)"
    )
    diagram.add_argument("scenario", help="scenario name or YAML path")
    diagram.add_argument("--out", default=None, help="output .dot file (default: stdout)")
    # Checked here, not by argparse, so that a bad one is one line (no usage).
    diagram.add_argument(
        "--depth", default="1", metavar="N", help="subsystem depth to expand (1: the layers)"
    )
    add_overrides_argument(diagram)
    campaign = commands.add_parser(
        "campaign", help="run a campaign of seeded runs in parallel into a results table"
    )
    campaign.add_argument("spec", help="campaign name (configs/campaigns/NAME.yaml) or YAML path")
    # Numbers are checked here, not by argparse, so that a bad one is one line (no usage).
    campaign.add_argument(
        "--out", metavar="DIR", help="campaign folder (created; the same one resumes)"
    )
    campaign.add_argument("--runs", metavar="N", help="number of runs (default: the spec's)")
    campaign.add_argument("--workers", metavar="N", help="parallel workers (default: the CPUs)")
    campaign.add_argument(
        "--engine", default="local", metavar="{local,ray}", help="local processes or Ray"
    )
    campaign.add_argument(
        "--address", metavar="ADDR", help="a Ray cluster's address (with --engine ray)"
    )
    campaign.add_argument(
        "--keep-runs", action="store_true", help="write every run's folder, not only failures"
    )
    campaign.add_argument(
        "--no-progress", action="store_true", help="no progress line (none unless stderr is a tty)"
    )
    return parser


def _error(message) -> int:
    print(f"canopies-drake: error: {message}", file=sys.stderr)
    return 2


# --- diagram ---------------------------------------------------------------------------------


def _write_diagram(args) -> str:
    from canopies_drake.runner import build_diagram

    depth = _integer("--depth", args.depth, minimum=0)
    scenario = load_scenario(args.scenario, args.overrides)
    dot = build_diagram(scenario).diagram.GetGraphvizString(max_depth=depth)
    if args.out is None:
        return dot
    path = Path(args.out)
    if not path.parent.is_dir():
        raise ConfigError(f"--out {path}: the folder {path.parent} does not exist")
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(dot)
    tmp.replace(path)  # never a half-written file
    return f"wrote {path}"


# --- list ------------------------------------------------------------------------------------


def _description(path: Path) -> str:
    """The scenario file's leading comment block, joined into one line."""
    lines = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    return " ".join(lines)


def scenario_list(width: int = 100) -> str:
    """One line per scenario under ``configs/scenarios/``: its name and the start of its
    leading comment, cut to ``width`` characters."""
    paths = sorted((CONFIGS_DIR / "scenarios").glob("*.yaml"))
    pad = max(len(p.stem) for p in paths) + 2
    rows = []
    for p in paths:
        text = _description(p)
        room = width - pad
        if len(text) > room:
            text = text[: room - 3].rstrip() + "..."
        rows.append(f"{p.stem:<{pad}}{text}")
    return "\n".join(rows)


# --- report ----------------------------------------------------------------------------------


def _value(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}={_value(v)}" for k, v in value.items())
    if isinstance(value, list):
        return "; ".join(_value(v) for v in value)
    return str(value)


def report(folder: str) -> str:
    """A run folder's verdict, its summary's figures and its events, or a campaign folder's
    statistics (:func:`canopies_drake.analysis.format_campaign`), as text. A folder that is
    neither raises RunDataError, one line."""
    from canopies_drake.analysis import (
        CAMPAIGN_FILES,
        RUN_FILES,
        RunDataError,
        format_campaign,
        format_verdict,
        is_campaign_folder,
        load_run,
    )

    path = Path(folder)
    if is_campaign_folder(path):
        return format_campaign(path)
    if path.is_dir() and not any((path / f).exists() for f in RUN_FILES):
        raise RunDataError(
            f"{path} is neither a run folder nor a campaign folder (as a run folder it is "
            f"incomplete: missing {', '.join(RUN_FILES)}; a campaign folder holds "
            f"{' and '.join(CAMPAIGN_FILES[:2])})"
        )
    run = load_run(folder)
    lines = [format_verdict(run)]
    interrupted = run.summary.get("interrupted")
    if interrupted:
        lines.append(f"interrupted at t = {interrupted['at_s']:.2f} s: {interrupted['reason']}")
    lines.append("figures:")
    for key, value in run.summary.items():
        if key not in ("verdict", "interrupted"):
            lines.append(f"  {key}: {_value(value)}")
    lines.append(f"events ({len(run.events)}):")
    for e in run.events:
        detail = {k: v for k, v in e.items() if k not in ("time", "kind", "phase", "side", "bunch")}
        what = f"{e.get('kind', '?'):<16} -> {e.get('phase', '?'):<14} {e.get('side', '')} "
        what += f"{e.get('bunch', '')} {_value(detail) if detail else ''}"
        lines.append(f"  {float(e.get('time', float('nan'))):8.2f} s  {what.rstrip()}")
    return "\n".join(lines)


# --- run -------------------------------------------------------------------------------------


class ProgressBar:
    """A one-line progress bar on ``stream``: simulated time against the duration, the
    real-time factor so far and the wall time left at that rate."""

    def __init__(self, stream=sys.stderr, width: int = 30):
        self._stream, self._width = stream, width

    def __call__(self, t: float, duration: float, wall: float) -> None:
        frac = min(1.0, t / duration) if duration > 0 else 1.0
        filled = round(frac * self._width)
        rtf = t / wall if wall > 0 else float("inf")
        left = (duration - t) / rtf if rtf > 0 else float("inf")
        self._stream.write(
            f"\r[{'#' * filled}{'.' * (self._width - filled)}] {t:6.1f}/{duration:.1f} s"
            f"  {rtf:4.1f}x real time  ~{left:4.0f} s left "
        )
        self._stream.flush()

    def close(self) -> None:
        self._stream.write("\n")
        self._stream.flush()


def _check_run_name(name: str | None) -> None:
    if name is None:
        return
    try:
        check_name(name)
    except ValueError:
        raise ConfigError(
            f"--name: expected a run folder name, one path component not starting with '.', "
            f"got {name!r}"
        ) from None


def _set_lcm_url(scenario, url: str, hardware: bool) -> None:
    """``--lcm-url``: the URL of the scenario's twin bus; ConfigError without ``--hardware`` or
    for a URL that is not LCM's."""
    from canopies_drake.scenarios import check_lcm_buses, twin_bus

    if not hardware:
        raise ConfigError("--lcm-url: only with --hardware (the simulation uses no LCM)")
    twin_bus(scenario).lcm_url = url
    try:
        check_lcm_buses(scenario.lcm_buses)
    except ValueError as e:
        raise ConfigError(f"--lcm-url: {e}") from None


def _run(args) -> int:
    try:
        _check_run_name(args.name)
        scenario = load_scenario(args.scenario, args.overrides)
        if args.lcm_url is not None:
            _set_lcm_url(scenario, args.lcm_url, args.hardware)
        from canopies_drake.runner import RunInterrupted, run  # Drake only when needed
    except ConfigError as e:
        return _error(e)
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
        _print(f"meshcat: {meshcat.web_url()} (open it to watch the run)")
    bar = None if args.no_progress or not sys.stderr.isatty() else ProgressBar()
    try:
        folder = run(
            scenario,
            args.out,
            name=args.name,
            record=not args.no_recording,
            meshcat=meshcat,
            progress=bar,
            live=args.meshcat,
            hardware=args.hardware,
        )
    except (ConfigError, RunFolderError) as e:
        return _error(e)
    except RunInterrupted as e:
        if bar is not None:
            bar.close()
        print(f"canopies-drake: {e}", file=sys.stderr)
        return EXIT_INTERRUPTED if isinstance(e.__cause__, KeyboardInterrupt) else 1
    except KeyboardInterrupt:  # before the simulation started: no folder was written
        print("canopies-drake: interrupted before the simulation; no run folder", file=sys.stderr)
        return EXIT_INTERRUPTED
    if bar is not None:
        bar.close()
    lines = [
        f"run folder: {folder}",
        f"  summary:   {folder / 'summary.json'}  (canopies-drake report {folder})",
    ]
    if not (args.no_recording or args.hardware):  # on hardware there is no scene to record
        lines.append(f"  recording: {folder / 'recording.html'} (open in a browser)")
    _print("\n".join(lines))
    if args.meshcat and sys.stdin.isatty():
        input("Meshcat stays up until you press Enter ")
    return 0


# --- campaign --------------------------------------------------------------------------------


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    h, rest = divmod(seconds, 3600)
    return f"{h}h{rest // 60:02d}m" if h else f"{rest // 60}m{rest % 60:02d}s"


class CampaignProgressLine:
    """One line on ``stream``: runs done of the total, how many failed, the ETA."""

    def __init__(self, stream=sys.stderr):
        self._stream = stream

    def __call__(self, p) -> None:
        eta = "" if p.eta_s is None else f", ~{_duration(p.eta_s)} left"
        self._stream.write(f"\r{p.done}/{p.total} runs done, {p.failed} failed{eta}   ")
        self._stream.flush()

    def close(self) -> None:
        self._stream.write("\n")
        self._stream.flush()


def _integer(option: str, text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < minimum:
        raise ConfigError(f"{option}: expected an integer >= {minimum}, got {text!r}")
    return value


def _positive(option: str, text: str | None) -> int | None:
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise ConfigError(f"{option}: expected a positive integer, got {text!r}")
    return value


def _campaign(args) -> int:
    from canopies_drake.campaign import CampaignInterrupted, load_campaign, run_campaign
    from canopies_drake.campaign.local import WorkerStartError
    from canopies_drake.campaign.ray_engine import RayMissing

    try:
        if args.out is None:
            raise ConfigError("--out: required, the campaign folder (e.g. --out campaigns/x)")
        runs = _positive("--runs", args.runs)
        workers = _positive("--workers", args.workers)
        spec = load_campaign(args.spec, runs=runs)
    except ConfigError as e:
        return _error(e)
    bar = None if args.no_progress or not sys.stderr.isatty() else CampaignProgressLine()
    try:
        outcome = run_campaign(
            spec,
            args.out,
            workers=workers,
            engine=args.engine,
            address=args.address,
            keep_runs=args.keep_runs,
            progress=bar,
        )
    except (ConfigError, RayMissing) as e:
        return _error(e)
    except WorkerStartError as e:
        if bar is not None:
            bar.close()
        print(f"canopies-drake: {e}", file=sys.stderr)
        return 1
    except CampaignInterrupted as e:
        if bar is not None:
            bar.close()
        print(f"canopies-drake: {e}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if bar is not None:
        bar.close()
    failed = outcome.rows - outcome.passed
    return _print(
        f"campaign: {outcome.rows} runs ({outcome.passed} passed, {failed} failed, "
        f"{outcome.errors} with an error; {outcome.session} run now)\n"
        f"  results: {outcome.table}"
    )


def _print(text: str) -> int:
    """Prints ``text``; a reader that stops reading (``| head``) is not an error (status 0)."""
    try:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()
    except BrokenPipeError:
        # Python flushes stdout again at exit, into the same closed pipe: point it elsewhere.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "list":
        return _print(scenario_list())
    if args.command == "report":
        from canopies_drake.analysis import RunDataError

        try:
            text = report(args.folder)
        except RunDataError as e:
            return _error(e)
        return _print(text)
    if args.command == "diagram":
        try:
            text = _write_diagram(args)
        except (ConfigError, OSError) as e:
            return _error(e)
        return _print(text)
    if args.command == "campaign":
        return _campaign(args)
    return _run(args)


if __name__ == "__main__":
    sys.exit(main())
