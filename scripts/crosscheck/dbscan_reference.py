#!/usr/bin/env python3
"""Reference DBSCAN labels from scikit-learn.

    dbscan_reference.py POINTS.csv [OUT.json]

POINTS.csv has the header x,y,z (metres). For each configuration below (the paper's DBSCAN1 and DBSCAN2 and
two more), prints or writes sklearn.cluster.DBSCAN(eps, min_samples).fit(X).labels_.
"""

import json
import sys

import numpy as np
from sklearn.cluster import DBSCAN

CONFIGS = [(0.3, 4), (0.3, 8), (0.15, 3), (0.5, 10)]


def main():
    points = np.loadtxt(sys.argv[1], delimiter=",", skiprows=1, dtype=np.float64)
    out = {"configs": []}
    for eps, min_pts in CONFIGS:
        labels = DBSCAN(eps=eps, min_samples=min_pts).fit(points).labels_
        out["configs"].append({"eps_m": eps, "min_pts": min_pts, "labels": [int(v) for v in labels]})
    text = json.dumps(out) + "\n"
    if len(sys.argv) > 2:
        open(sys.argv[2], "w").write(text)
    else:
        sys.stdout.write(text)


if __name__ == "__main__":
    main()
