#!/usr/bin/env python3
"""An operator's report: how many people, beds and robots were in a zone over a time range.

    python clients/python/examples/occupancy_report.py --zone area-1 --from -1h --bucket 5m
    python clients/python/examples/occupancy_report.py --from 1765700000 --to 1765703600 --csv

Times: `now`, relative (`-15m`, `-2h`, `-1d`) or Unix seconds. Without --zone, every zone.
"""

import argparse
import csv
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))
import grpc  # noqa: E402

from corridor_client import Client, class_name, parse_duration_s, parse_instant_ns  # noqa: E402


def relative_times_as_values(argv):
    """`--from -1h` would read as an option to argparse: make it `--from=-1h`."""
    out, skip = [], False
    for i, a in enumerate(argv):
        if skip:
            skip = False
            continue
        if a in ("--from", "--to") and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            out.append(f"{a}={argv[i + 1]}")
            skip = True
        else:
            out.append(a)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--server", default="127.0.0.1:50051")
    ap.add_argument("--token", help="client token (default: $CORRIDOR_TOKEN)")
    ap.add_argument("--ca-pem", help="CA certificate (PEM) of a TLS server")
    ap.add_argument("--zone", action="append", help="zone id (repeatable; default: all zones)")
    ap.add_argument("--from", dest="start", default="-1h")
    ap.add_argument("--to", dest="end", default="now")
    ap.add_argument("--bucket", default="5m", help="bucket width: 30s, 5m, 1h, ...")
    ap.add_argument("--csv", action="store_true", help="CSV on stdout instead of a table")
    args = ap.parse_args(relative_times_as_values(sys.argv[1:]))

    now = time.time_ns()
    start, end = parse_instant_ns(args.start, now), parse_instant_ns(args.end, now)
    bucket_s = parse_duration_s(args.bucket)
    with Client(args.server, token=args.token, ca_pem=args.ca_pem) as c:
        try:
            c.wait_ready(10)
            zones = {z.zone_id: z for z in c.zones()}
        except (grpc.FutureTimeoutError, grpc.RpcError) as e:
            sys.exit(f"occupancy_report: server {args.server}: {e}")
        wanted = args.zone or list(zones)
        unknown = [z for z in wanted if z not in zones]
        if unknown:
            sys.exit(f"occupancy_report: no zone {', '.join(unknown)}; zones: {', '.join(zones)}")
        writer = csv.writer(sys.stdout) if args.csv else None
        if writer:
            writer.writerow(["zone", "bucket_start_unix_s", "samples", "total_min", "total_mean", "total_max",
                             "person_mean", "bed_mean", "robot_mean"])
        for zid in wanted:
            try:
                series = c.occupancy_series(zid, start, end, bucket_s)
            except grpc.RpcError as e:
                sys.exit(f"occupancy_report: {zid}: {e.code().name}: {e.details()}")
            z = zones[zid]
            if not writer:
                print(f"zone {zid} ({z.name}), level {z.level_name}, "
                      f"{time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(start / 1e9))} to "
                      f"{time.strftime('%H:%M:%S', time.localtime(end / 1e9))}, buckets of {bucket_s:g} s")
                print(f"  {'start':>8}  {'samples':>7}  {'min':>4} {'mean':>6} {'max':>4}   "
                      f"{'people':>6} {'beds':>5} {'robots':>6}")
            for b in series.buckets:
                per = {class_name(c.object_class): c.stats.mean for c in b.per_class}
                if writer:
                    writer.writerow([zid, b.start_unix_ns / 1e9, b.samples, b.total.min, f"{b.total.mean:.3f}",
                                     b.total.max, f"{per.get('person', 0):.3f}", f"{per.get('bed', 0):.3f}",
                                     f"{per.get('robot', 0):.3f}"])
                elif b.samples:
                    print(f"  {time.strftime('%H:%M:%S', time.localtime(b.start_unix_ns / 1e9)):>8}  "
                          f"{b.samples:>7}  {b.total.min:>4} {b.total.mean:>6.2f} {b.total.max:>4}   "
                          f"{per.get('person', 0):>6.2f} {per.get('bed', 0):>5.2f} {per.get('robot', 0):>6.2f}")
                else:
                    print(f"  {time.strftime('%H:%M:%S', time.localtime(b.start_unix_ns / 1e9)):>8}  "
                          f"{0:>7}  {'no data':>17}")


if __name__ == "__main__":
    main()
