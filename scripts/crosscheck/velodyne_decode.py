"""Decodes a pcap of Velodyne VLP-16 packets with the `velodyne-decoder`
package (a peer implementation of the packet format) and prints every point.

Usage: velodyne_decode.py CAPTURE.pcap
Prints JSON: {"scans": S, "points": [[x, y, z, intensity, us_since_epoch, ring, return_type], ...]}
(return_type: 1 strongest, 2 last, 3 both).
"""

import json
import sys

import numpy as np
import velodyne_decoder as vd


def main():
    config = vd.Config(model=vd.Model.VLP16)
    rows = []
    scans = 0
    for stamp, points in vd.read_pcap(sys.argv[1], config):
        scans += 1
        # `time` is relative to the scan's device stamp (s since the epoch: the
        # packet's µs past the hour placed in the host's hour).
        t_us = (np.float64(stamp.device) + points[:, vd.PointField.time].astype(np.float64)) * 1e6
        kind = points[:, vd.PointField.return_type].astype(np.int64)
        for p, t, k in zip(points, t_us, kind):
            rows.append([float(p[0]), float(p[1]), float(p[2]), float(p[3]), float(t),
                         int(p[vd.PointField.ring]), int(k)])
    print(json.dumps({"scans": scans, "points": rows}))


if __name__ == "__main__":
    main()
