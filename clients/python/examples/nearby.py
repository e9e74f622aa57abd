#!/usr/bin/env python3
"""A bed asks the center which people are within R metres of it, predicted to now,
then subscribes and prints every update.

    python clients/python/examples/nearby.py --server 127.0.0.1:50051 --pose 12.5,0 --radius 5
    python clients/python/examples/nearby.py --bed 7 --radius 4      # follow tracked bed #7

The bed's pose is either fixed (--pose x,y, map frame, metres) or taken from its
own track in the world state (--bed ID, re-read at every update).
"""

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))
import grpc  # noqa: E402

from corridor_client import Client, class_name, distance_m  # noqa: E402


def bed_position(snapshot, bed_id):
    for o in snapshot.objects:
        if o.id == bed_id:
            return o.state.x_m, o.state.y_m
    return None


def describe(snap, x, y, radius, skip_id=None):
    people = sorted(
        (o for o in snap.objects if o.id != skip_id and distance_m(o, x, y) <= radius),
        key=lambda o: distance_m(o, x, y),
    )
    stamp = time.strftime("%H:%M:%S", time.localtime(snap.stamp_unix_ns / 1e9))
    head = f"{stamp}.{snap.stamp_unix_ns // 1_000_000 % 1000:03d} cycle {snap.fusion_cycle}: " \
           f"{len(people)} within {radius:g} m of ({x:.2f}, {y:.2f})"
    rows = [
        f"    {class_name(o.object_class)} #{o.id} at ({o.state.x_m:.2f}, {o.state.y_m:.2f}) m, "
        f"{distance_m(o, x, y):.2f} m away, {o.state.speed_mps:.2f} m/s, "
        f"p(exist) {o.existence_probability:.2f}"
        for o in people
    ]
    return "\n".join([head] + rows), len(people)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--server", default="127.0.0.1:50051")
    ap.add_argument("--token", help="client token (default: $CORRIDOR_TOKEN)")
    ap.add_argument("--ca-pem", help="CA certificate (PEM) of a TLS server")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--pose", default="12.5,0", help="x,y of the bed (map frame, m)")
    where.add_argument("--bed", type=int, help="follow this tracked bed's id instead")
    ap.add_argument("--radius", type=float, default=5.0, help="metres")
    ap.add_argument("--classes", default="person", help="comma-separated: person,bed,robot,unknown")
    ap.add_argument("--rate-hz", type=float, default=2.0)
    ap.add_argument("--count", type=int, default=0, help="stop after this many updates (0: never)")
    args = ap.parse_args()

    classes = [c for c in args.classes.split(",") if c]
    with Client(args.server, token=args.token, ca_pem=args.ca_pem) as c:
        try:
            c.wait_ready(10)
        except grpc.FutureTimeoutError:
            sys.exit(f"nearby: no server at {args.server}")
        try:
            first = c.snapshot()
        except grpc.RpcError as e:
            sys.exit(f"nearby: {e.code().name}: {e.details()}")
        if args.bed is not None:
            pos = bed_position(first, args.bed)
            if pos is None:
                sys.exit(f"nearby: no track #{args.bed} in the world right now")
        else:
            pos = tuple(float(v) for v in args.pose.split(","))
        x, y = pos
        # One question, answered for now: who is near me?
        snap = c.snapshot(circle=(x, y, args.radius), classes=classes)
        text, _ = describe(snap, x, y, args.radius, skip_id=args.bed)
        print("now:", text, flush=True)

        # Then keep listening.
        done = 0
        while args.count == 0 or done < args.count:
            # A followed bed moves: re-centre the subscription on it each update.
            stream = c.subscribe(circle=(x, y, args.radius + 2.0), classes=classes + (["bed"] if args.bed else []),
                                 rate_hz=args.rate_hz)
            for snap in stream:
                if args.bed is not None:
                    pos = bed_position(snap, args.bed) or (x, y)
                    moved = abs(pos[0] - x) + abs(pos[1] - y) > 1.0
                    x, y = pos
                text, _ = describe(snap, x, y, args.radius, skip_id=args.bed)
                print(text, flush=True)
                done += 1
                if args.count and done >= args.count:
                    stream.cancel()
                    break
                if args.bed is not None and moved:
                    stream.cancel()
                    break


if __name__ == "__main__":
    main()
