"""bws inspect: prints the channels, message counts, time range and metadata of an MCAP file."""

from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("inspect", help="show what a run.mcap holds", description=__doc__)
    p.add_argument("file", type=Path, metavar="FILE.mcap", help="an MCAP file, e.g. OUT/run.mcap")
    p.add_argument(
        "--recover",
        action="store_true",
        help="read a truncated file (writer killed) as far as its complete chunks go",
    )
    p.set_defaults(run=run)


def _seconds(s: float | None) -> str:
    return "-" if s is None else f"{s:.6f} s"


def format_info(info) -> str:
    """Returns the text `bws inspect` prints for an McapInfo."""
    lines = [
        (f"file: {info.path} ({info.size_bytes / 1e6:.3f} MB), written by "
        f"{info.library or 'unknown'}")
    ]
    if info.complete:
        lines.append(
            f"state: complete (footer, summary and index; {info.chunk_count} chunks, "
            f"{'/'.join(info.compression) or 'no'} compression)"
        )
    else:
        lines.append(
            f"state: TRUNCATED (no footer or summary); recovered {info.message_count} messages "
            f"from {info.chunk_count} complete chunks; reading stopped at: "
            f"{info.problem or 'end of file'}"
        )
    zero = info.log_time_zero_ns
    at = ""
    if zero:
        when = datetime.fromtimestamp(zero / 1e9, UTC).isoformat(timespec="milliseconds")
        at = f"; simulated time 0 at log time {zero} ns, {when}"
    lines.append(
        f"time range: {_seconds(info.simulated_s(info.start_ns))} to "
        f"{_seconds(info.simulated_s(info.end_ns))} of simulated time "
        f"({info.message_count} messages{at})"
    )
    end = info.metadata.get("bws.end")
    if end:
        msg = end.get("message", "")
        lines.append(f"ended: {end.get('ended', 'unknown')}" + (f" ({msg})" if msg else ""))
    else:
        lines.append(
            "ended: unknown (no end record: the writing process stopped before the run ended)"
        )
    lines.append("channels:")
    w_topic = max([5] + [len(c.topic) for c in info.channels])
    w_schema = max([6] + [len(c.schema_name) for c in info.channels])
    lines.append(
        f"  {'topic':{w_topic}s}  {'schema':{w_schema}s}  {'encoding':18s} {'messages':>9s}"
    )
    for c in info.channels:
        enc = f"{c.schema_encoding or '-'}/{c.message_encoding}"
        lines.append(
            f"  {c.topic:{w_topic}s}  {c.schema_name:{w_schema}s}  {enc:18s} {c.message_count:9d}"
        )
    lines.append("metadata:")
    if not info.metadata:
        lines.append("  (none)")
    for name, entries in info.metadata.items():
        lines.append(f"  {name}:")
        for k, v in entries.items():
            lines.append(f"    {k} = {v}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: it loads numpy, which importing this module does not.
    from bws_mj.mcap import read_info

    info = read_info(args.file, recover=args.recover, verify=True)
    print(format_info(info))
    return 0
