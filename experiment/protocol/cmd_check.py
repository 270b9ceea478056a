"""``phri check PROTOCOL [--participant ID] [--json]``: validate a protocol and print a participant's run sheet.

Without ``--participant`` the protocol is validated and summarised (and, for a Latin square, every row is
listed); with it, the run sheet of that participant is printed: order, levels, first target, direction,
durations. Exit 0 when valid, 2 (via the CLI) with ``FILE:LINE: field: message`` otherwise.
"""

from __future__ import annotations

import argparse
import json

from experiment.protocol.loader import load_protocol
from experiment.protocol.ordering import williams_square
from experiment.protocol.runsheet import check_runsheet, format_runsheet


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("protocol", help="protocol YAML file (schema phri-protocol/1)")
    parser.add_argument("--participant", metavar="ID", help="print the run sheet of this participant (e.g. P07)")
    parser.add_argument("--json", action="store_true", help="print the run sheet as JSON")


def run(args: argparse.Namespace) -> int:
    import sys

    from experiment.protocol.plausibility import protocol_warnings

    proto = load_protocol(args.protocol)
    for w in protocol_warnings(proto):  # valid but implausible: said, never silently accepted
        print(f"WARNING: {w}", file=sys.stderr)
    if args.participant is not None:  # "" is an (invalid) id, not "no id"
        sheet = check_runsheet(proto, args.participant)
        print(json.dumps(sheet.to_dict(), indent=2) if args.json else format_runsheet(sheet))
        return 0
    # validate the tasks too, with a representative participant
    check_runsheet(proto, "P01")
    ids = [c.id for c in proto.conditions]
    print(
        f"{args.protocol}: valid {proto.experiment} protocol v{proto.version} ({proto.task}){' [PILOT]' * proto.pilot}"
    )
    print(f"  sha256 {proto.sha256}")
    levels = ", ".join(f"{c.id}={proto.peak_force_N(c.id):g} N" for c in proto.conditions)
    print(f"  conditions {levels}")
    cons = proto.resolved_constraints
    if cons is not None:
        src = proto.constraints_source.get("file", "inline")
        print(
            f"  constraints force {cons.force_N:g} N, velocity {cons.velocity_mps:g} m/s, "
            f"acceleration {cons.acceleration_mps2:g} m/s^2 ({src})"
        )
    print(f"  order policy {proto.order.policy}")
    if proto.order.policy == "latin_square":
        for r, row in enumerate(williams_square(len(ids))):
            print(f"    row {r + 1}: {' '.join(ids[i] for i in row)}")
    print(f"  questionnaires {', '.join(proto.all_questionnaires()) or 'none'}")
    return 0
