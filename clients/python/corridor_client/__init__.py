"""A small client of the corridor center server's gRPC API (corridor.v1).

    from corridor_client import Client
    c = Client("127.0.0.1:50051", token="...")   # or $CORRIDOR_TOKEN
    snap = c.snapshot(circle=(x_m, y_m, radius_m), classes=["person"])
    for snap in c.subscribe(circle=(x, y, r), rate_hz=2): ...

The generated stubs (package ``corridor.v1``) come from ``generate.py``.
Everything is in the ``map`` frame: metres, radians, Unix nanoseconds on the
server clock.
"""

from __future__ import annotations

import math
import os
import time
from typing import Iterable, Iterator, Optional, Sequence, Tuple

import grpc

try:
    from corridor.v1 import common_pb2, fleet_pb2, fleet_pb2_grpc, occupancy_pb2, occupancy_pb2_grpc
    from corridor.v1 import world_pb2, world_pb2_grpc
except ImportError as e:  # pragma: no cover - a message for people, not tests
    raise ImportError(
        "corridor.v1 stubs not found: run `python clients/python/generate.py` first "
        "(needs grpcio-tools)"
    ) from e

CLASSES = {
    "unknown": common_pb2.OBJECT_CLASS_UNKNOWN,
    "person": common_pb2.OBJECT_CLASS_PERSON,
    "bed": common_pb2.OBJECT_CLASS_BED,
    "robot": common_pb2.OBJECT_CLASS_ROBOT,
}
CLASS_NAMES = {v: k for k, v in CLASSES.items()}


def class_name(value: int) -> str:
    """`person`, `bed`, `robot`, `unknown` (or `unspecified`)."""
    return CLASS_NAMES.get(value, "unspecified")


def parse_duration_s(text: str) -> float:
    """`90s`, `15m`, `1h`, `1d`, `500ms` or plain seconds."""
    units = {"ms": 1e-3, "s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0, "d": 86400.0}
    text = text.strip()
    for unit in sorted(units, key=len, reverse=True):
        if text.endswith(unit):
            return float(text[: -len(unit)]) * units[unit]
    return float(text)


def parse_instant_ns(text: str, now_ns: Optional[int] = None) -> int:
    """`now`, `-15m` (before now) or Unix seconds, as Unix nanoseconds."""
    now_ns = time.time_ns() if now_ns is None else now_ns
    text = text.strip()
    if text == "now":
        return now_ns
    if text.startswith("-"):
        return now_ns - int(parse_duration_s(text[1:]) * 1e9)
    return int(float(text) * 1e9)


class Client:
    """One channel to a server. `token` (default: $CORRIDOR_TOKEN) is sent as
    `authorization: Bearer <token>`: a robot token reads the world state, an
    operator token everything."""

    def __init__(self, server: str = "127.0.0.1:50051", token: Optional[str] = None, timeout_s: float = 5.0,
                 ca_pem: Optional[str] = None):
        """`ca_pem`: path of the CA certificate of a TLS server (then TLS is used)."""
        if ca_pem:
            with open(ca_pem, "rb") as f:
                creds = grpc.ssl_channel_credentials(root_certificates=f.read())
            self.channel = grpc.secure_channel(server, creds)
        else:
            self.channel = grpc.insecure_channel(server)
        self.timeout_s = timeout_s
        token = token if token is not None else os.environ.get("CORRIDOR_TOKEN", "")
        self.metadata = (("authorization", f"Bearer {token}"),) if token else ()
        self.world = world_pb2_grpc.WorldStateStub(self.channel)
        self.fleet = fleet_pb2_grpc.FleetStub(self.channel)
        self.occupancy = occupancy_pb2_grpc.OccupancyStub(self.channel)

    def close(self) -> None:
        self.channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def wait_ready(self, timeout_s: float = 10.0) -> None:
        grpc.channel_ready_future(self.channel).result(timeout=timeout_s)

    @staticmethod
    def world_filter(
        circle: Optional[Tuple[float, float, float]] = None,
        classes: Iterable[str] = (),
        trail_points: int = 0,
        min_existence: float = 0.0,
    ) -> "world_pb2.WorldFilter":
        f = world_pb2.WorldFilter(
            classes=[CLASSES[c] for c in classes],
            trail_points=trail_points,
            min_existence_probability=min_existence,
        )
        if circle is not None:
            x, y, r = circle
            f.region.circle.center.x_m = x
            f.region.circle.center.y_m = y
            f.region.circle.radius_m = r
        return f

    def snapshot(self, horizon_s: float = 0.0, **filter_args) -> "world_pb2.WorldSnapshot":
        """The world predicted to now + `horizon_s`, filtered."""
        req = world_pb2.SnapshotRequest(filter=self.world_filter(**filter_args))
        req.horizon_ns = int(horizon_s * 1e9)
        return self.world.GetSnapshot(req, timeout=self.timeout_s, metadata=self.metadata)

    def subscribe(self, rate_hz: float = 0.0, horizon_s: float = 0.0, **filter_args) -> Iterator:
        """Snapshots as they are fused (latest wins, at most `rate_hz`)."""
        req = world_pb2.SubscribeRequest(
            filter=self.world_filter(**filter_args),
            max_rate_hz=rate_hz,
            horizon_ns=int(horizon_s * 1e9),
        )
        return self.world.Subscribe(req, metadata=self.metadata)

    def zones(self) -> Sequence:
        return self.occupancy.ListZones(
            occupancy_pb2.ListZonesRequest(), timeout=self.timeout_s, metadata=self.metadata
        ).zones

    def occupancy_series(self, zone_id: str, from_ns: int, to_ns: int, bucket_s: float):
        req = occupancy_pb2.QueryOccupancyRequest(
            zone_id=zone_id, from_unix_ns=from_ns, to_unix_ns=to_ns, bucket_ns=int(bucket_s * 1e9)
        )
        return self.occupancy.QueryOccupancy(req, timeout=self.timeout_s, metadata=self.metadata)

    def nodes(self):
        return self.fleet.ListNodes(
            fleet_pb2.ListNodesRequest(), timeout=self.timeout_s, metadata=self.metadata
        ).nodes


def distance_m(obj, x: float, y: float) -> float:
    return math.hypot(obj.state.x_m - x, obj.state.y_m - y)
