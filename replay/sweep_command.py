"""``workbench sweep``: run the RLS and the guarded design over many recordings and grid settings."""
from __future__ import annotations

from pathlib import Path

from workbench.errors import InputError
from workbench.files import check_outputs, replace_atomically

__all__ = ["register", "OUTPUT_FORMATS"]

#: file endings -o accepts
OUTPUT_FORMATS = (".parquet", ".csv")
AXES = ("x", "y")


def register(commands) -> None:
    """Add ``sweep`` to the ``commands`` sub-parsers."""
    from replay.sweep_ranking import RANK_METRICS

    sweep = commands.add_parser(
        "sweep", help="RLS and design over many recordings and (rho, p0, am1, am2) settings",
        description="Replay the paper's RLS with every combination of the --grid values over each recording's "
                    "identification rows, design the guarded RST controller from each final estimate, and write "
                    "one row per recording, axis and setting; print the best settings.")
    sweep.add_argument("runs", nargs="+", type=Path, metavar="RUN.mcap", help="recordings with axis/pos and axis/force_cmd")
    sweep.add_argument("--grid", action="append", default=[], metavar="KEY=START:STOP:COUNT|KEY=V1,V2,...",
                       help="values of one key (rho, p0, am1, am2); repeatable, every combination is run. "
                            "Keys not given keep the recording's logged value (else rho 0.99, p0 20, the default Am)")
    sweep.add_argument("--axis", choices=AXES, action="append", default=None,
                       help="axis to sweep (repeatable; default: every axis whose signals the recording has)")
    sweep.add_argument("-o", "--output", type=Path, metavar="RESULTS.parquet|RESULTS.csv",
                       help="write the whole table (Parquet or CSV, by the file ending)")
    sweep.add_argument("--rank-by", choices=RANK_METRICS, default="prediction_nrmse",
                       help="metric of the ranked summary, smaller is better (default prediction_nrmse)")
    sweep.add_argument("--top", type=int, default=5, metavar="N", help="settings shown per recording axis (default 5)")
    sweep.add_argument("--workers", type=int, metavar="N", help="local processes (default: one per CPU)")
    sweep.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on the Dask cluster of this scheduler (tcp://host:8786) instead of locally")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    sweep.set_defaults(run=_run_sweep)


def _check_output(path: Path | None, recordings: list) -> None:
    if path is None:
        return
    if path.suffix.lower() not in OUTPUT_FORMATS:
        raise InputError(f"--output {str(path)!r}: the file must end in {' or '.join(OUTPUT_FORMATS)}")
    check_outputs({"--output": path}, recordings)


def _write_table(table, path: Path) -> None:
    """Write ``table`` as CSV or Parquet (by ``path``'s suffix) through a temporary file."""
    def write(temporary: Path) -> None:
        if path.suffix.lower() == ".csv":
            table.to_csv(temporary, index=False)
        else:
            table.to_parquet(temporary, index=False, engine="pyarrow")
    replace_atomically(path, write, option="--output")


def load_sweep_data(paths, axes) -> list:
    """Read every recording and build its :class:`replay.sweep.SweepData` per axis; the first bad file
    raises :class:`InputError` naming it (before any work starts)."""
    from loggers.mcap_reader import read_recording
    from replay.sweep import sweep_data

    datas = []
    for path in paths:
        if not path.is_file():
            raise InputError(f"{str(path)!r}: no such file")
        recording = read_recording(path)  # a damaged file's InputError names it
        found, first_error = [], None
        for axis in axes or AXES:
            try:
                found.append(sweep_data(str(path), recording, axis))
            except InputError as error:
                if axes:
                    raise InputError(f"{str(path)!r}: {error}") from None
                first_error = first_error or error
        if not found:
            raise InputError(f"{str(path)!r}: {first_error}")
        datas.extend(found)
    return datas


def _print_summary(per_axis, overall, by: str, settings_count: int, keys) -> None:
    shown = ["recording", "axis", "setting", *keys, by, "converged_at_s", "design_reason", "closed_loop_radius"]
    shown = list(dict.fromkeys(shown))
    print(f"best {by} per recording axis ({settings_count} settings each; smaller is better)")
    print(per_axis[shown].to_string(index=False, float_format=lambda value: f"{value:.6g}"))
    if overall is not None:
        print(f"\nbest mean {by} over all recording axes")
        print(overall.to_string(index=False, float_format=lambda value: f"{value:.6g}"))


def _run_sweep(arguments) -> int:
    from replay.sweep import parse_grid, rank, sweep

    axes = [parse_grid(text) for text in arguments.grid]
    if arguments.top < 1:
        raise InputError(f"--top must be >= 1, got {arguments.top}")
    if arguments.workers is not None and arguments.workers < 1:
        raise InputError(f"--workers must be >= 1, got {arguments.workers}")
    _check_output(arguments.output, arguments.runs)
    datas = load_sweep_data(arguments.runs, arguments.axis and list(dict.fromkeys(arguments.axis)))
    table = sweep(datas, axes, workers=arguments.workers, scheduler=arguments.scheduler,
                  progress=not arguments.no_progress)
    keys = [axis.key for axis in axes] or ["rho", "p0"]
    per_axis, overall = rank(table, by=arguments.rank_by, top=arguments.top, keys=keys)
    if arguments.output is not None:
        _write_table(table, arguments.output)
    _print_summary(per_axis, overall, arguments.rank_by, int(table.groupby(["recording", "axis"]).size().max()), keys)
    if arguments.output is not None:
        print(f"\ntable: {arguments.output} ({len(table)} rows)")
    return 0
