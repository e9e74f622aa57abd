#!/usr/bin/env python3
"""Reads a corridor MCAP recording with the `mcap` Python library and its protobuf decoder.

    read_mcap.py FILE   # prints a JSON summary of what Python sees

Every message is decoded with the schema embedded in the file (no corridor code involved), so this checks
that recordings are self-describing and readable by the wider MCAP ecosystem.
"""

import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(path):
    out = {"channels": {}, "metadata": {}, "points": 0, "detections": 0, "ground_truth_objects": 0,
           "calibrated_nodes": [], "first_log_time": None, "last_log_time": None}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for record in reader.iter_metadata():
            out["metadata"][record.name] = dict(record.metadata)
        for schema, channel, message, proto in reader.iter_decoded_messages():
            ch = out["channels"].setdefault(channel.topic, {"schema": schema.name, "messages": 0})
            ch["messages"] += 1
            t = message.log_time
            out["first_log_time"] = t if out["first_log_time"] is None else min(out["first_log_time"], t)
            out["last_log_time"] = t if out["last_log_time"] is None else max(out["last_log_time"], t)
            name = schema.name
            if name == "corridor.v1.PointCloud":
                n = len(proto.x_m)
                assert len(proto.y_m) == n and len(proto.z_m) == n and len(proto.ring) == n, "ragged point arrays"
                assert len(proto.intensity) == n
                assert proto.node_capture_unix_ns == message.log_time
                out["points"] += n
            elif name == "corridor.v1.DetectionFrame":
                for d in proto.detections:
                    assert 0.0 <= d.score <= 1.0 and d.box.x_min_px < d.box.x_max_px
                out["detections"] += len(proto.detections)
            elif name == "corridor.v1.GroundTruthFrame":
                out["ground_truth_objects"] += len(proto.objects)
            elif name == "corridor.v1.NodeDescription":
                assert len(proto.lidar.ring_elevations_rad) > 0
                out["calibrated_nodes"].append(proto.node_id)
    json.dump(out, sys.stdout, indent=2, sort_keys=True)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main(sys.argv[1])
