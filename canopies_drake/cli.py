"""``canopies-drake``: run scenarios from the command line.

    canopies-drake run SCENARIO [--out DIR] [--name NAME] [--set key.path=value ...]
                       [--no-recording]
    canopies-drake diagram SCENARIO [--out FILE.dot] [--depth N] [--set key.path=value ...]

SCENARIO is a name under ``configs/scenarios/`` or a path to a scenario YAML file. Every
``--set`` override is YAML (``--set station.time_step=0.001``). Bad input prints one line
naming the file or option, the key and the expected form, and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from canopies_drake.config import ConfigError
from canopies_drake.run_folder import RunFolderError
from canopies_drake.scenarios import load_scenario


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="canopies-drake", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="simulate a scenario and write a run folder")
    run.add_argument("scenario", help="scenario name (configs/scenarios/NAME.yaml) or YAML path")
    run.add_argument("--out", default="runs", help="parent directory of the run folder")
    run.add_argument("--name", default=None, help="run folder name (default: a timestamp)")
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field (YAML value)",
    )
    run.add_argument("--no-recording", action="store_true", help="skip recording.html")
    diagram = commands.add_parser(
        "diagram", help="write the harvest diagram's Graphviz (Figure 2 of the paper)"
    )
    diagram.add_argument("scenario", help="scenario name or YAML path")
    diagram.add_argument("--out", default=None, help="output .dot file (default: stdout)")
    diagram.add_argument(
        "--depth", type=int, default=1, help="subsystem depth to expand (1: the layers)"
    )
    diagram.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field (YAML value)",
    )
    return parser


def _write_diagram(args) -> str:
    from canopies_drake.diagram import build_harvest_diagram

    scenario = load_scenario(args.scenario, args.overrides)
    dot = build_harvest_diagram(scenario).diagram.GetGraphvizString(max_depth=args.depth)
    if args.out is None:
        return dot
    path = Path(args.out)
    if not path.parent.is_dir():
        raise ConfigError(f"--out {path}: the folder {path.parent} does not exist")
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(dot)
    tmp.replace(path)  # never a half-written file
    return f"wrote {path}"


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "diagram":
        try:
            print(_write_diagram(args))
        except (ConfigError, OSError) as e:
            print(f"canopies-drake: error: {e}", file=sys.stderr)
            return 2
        return 0
    try:
        scenario = load_scenario(args.scenario, args.overrides)
        from canopies_drake.runner import run  # imports Drake's systems only when needed

        folder = run(scenario, args.out, name=args.name, record=not args.no_recording)
    except (ConfigError, RunFolderError) as e:
        print(f"canopies-drake: error: {e}", file=sys.stderr)
        return 2
    print(f"run folder: {folder}")
    print(f"  summary:   {folder / 'summary.json'}")
    if not args.no_recording:
        print(f"  recording: {folder / 'recording.html'} (open in a browser)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
