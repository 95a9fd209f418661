"""Write the concealed-effect cases (workbench.concealed) as MCAP files, a truth.json and model files.

    python datasets/generate_concealed.py -o concealed-cases [--seed 0] [--only NAME-PART]

Per case: ``NAME.mcap`` (the recording, without its truth: the diagnosis's input), for table cases
``NAME.sim.mcap`` (the same run without the effect, its --sim), for generic cases ``NAME.model.toml``
(the plant with its effects, for ``workbench simulate --model``); ``truth.json`` lists every case with
its effects, their parameters, their share of the RMS force command, whether they are hidden in
the position and how much of their force a stand-in explains (``stand_in_r2``: from 0.9 on, the experiment
cannot tell the effect from the nominal model or another catalogue term).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from loggers.mcap_writer import write_recording  # noqa: E402
from workbench.concealed import blind, build_case, case_specs  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Write recordings in which a catalogue effect is present but "
                                                 "concealed (and null recordings), with their truth.")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="DIR", help="folder (created if missing)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the case list (default 0)")
    parser.add_argument("--only", metavar="TEXT", help="only the cases whose name contains TEXT")
    arguments = parser.parse_args(argv)
    if not arguments.output.resolve().parent.is_dir():
        print(f"generate_concealed: error: folder {str(arguments.output.resolve().parent)!r} does not exist",
              file=sys.stderr)
        return 2
    arguments.output.mkdir(exist_ok=True)
    specs = [s for s in case_specs(arguments.seed) if arguments.only is None or arguments.only in s.name]
    truth = []
    for spec in specs:
        case = build_case(spec)
        write_recording(blind(case.recording), arguments.output / f"{case.name}.mcap",
                        metadata_records={"case": {"name": case.name, "axis": case.axis, "kind": case.kind}})
        if case.sim_recording is not None:
            # the --sim is the nominal model's own simulation: it keeps its metadata (the model)
            write_recording(case.sim_recording, arguments.output / f"{case.name}.sim.mcap")
        if case.model_toml is not None:
            (arguments.output / f"{case.name}.model.toml").write_text(case.model_toml)
        truth.append(case.truth_json())
        effects = ", ".join(f"{e.name} {100 * e.share:.1f} %" for e in case.truth) or "null"
        print(f"{case.name}: {effects}")
    (arguments.output / "truth.json").write_text(json.dumps({"seed": arguments.seed, "cases": truth}, indent=2) + "\n")
    print(f"{len(truth)} cases in {arguments.output}/ (truth.json)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
