#!/usr/bin/env python3
"""Reference tracking metrics from py-motmetrics, the field's reference implementation.

    motmetrics_reference.py generate FIXTURES_DIR    # (re)write the fixture CSVs (seeded, deterministic)
    motmetrics_reference.py reference FIXTURES_DIR [OUT.json]
                                                     # metrics of every fixture, as corridor names them

Each fixture is a folder with gt.csv and hyp.csv (columns frame,id,x,y; metres). Distances are plain
Euclidean (not motmetrics' squared norm2squared_matrix), NaN beyond the gate, as corridor computes them.
"""

import json
import math
import sys
from pathlib import Path

GATE_M = 0.5


def read_csv(path):
    frames = {}
    with open(path) as f:
        header = f.readline().strip()
        assert header == "frame,id,x,y", header
        for line in f:
            if not line.strip():
                continue
            frame, oid, x, y = line.strip().split(",")
            frames.setdefault(int(frame), []).append((int(oid), float(x), float(y)))
    return frames


def reference(fixture_dir, gate_m=GATE_M):
    import motmetrics as mm
    import numpy as np

    gt = read_csv(fixture_dir / "gt.csv")
    hyp = read_csv(fixture_dir / "hyp.csv")
    acc = mm.MOTAccumulator(auto_id=False)
    for frame in sorted(set(gt) | set(hyp)):
        g = gt.get(frame, [])
        h = hyp.get(frame, [])
        d = np.full((len(g), len(h)), np.nan)
        for i, (_, gx, gy) in enumerate(g):
            for j, (_, hx, hy) in enumerate(h):
                dist = math.hypot(gx - hx, gy - hy)
                if dist <= gate_m:
                    d[i, j] = dist
        acc.update([o for o, _, _ in g], [o for o, _, _ in h], d, frameid=frame)
    names = ["num_frames", "num_objects", "num_predictions", "num_matches", "num_switches",
             "num_false_positives", "num_misses", "precision", "recall", "motp", "mota", "idf1",
             "idtp", "idfp", "idfn"]
    s = mm.metrics.create().compute(acc, metrics=names, name="x")

    def f(k):
        v = float(s[k].iloc[0])
        return None if math.isnan(v) else v

    def i(k):
        return int(round(float(s[k].iloc[0])))

    return {
        "frames": i("num_frames"), "num_objects": i("num_objects"), "num_predictions": i("num_predictions"),
        "matches": i("num_matches"), "id_switches": i("num_switches"), "fp": i("num_false_positives"),
        "fn": i("num_misses"), "precision": f("precision"), "recall": f("recall"), "avg_de_m": f("motp"),
        "motp_m": f("motp"), "mota": f("mota"), "idf1": f("idf1"), "idtp": i("idtp"), "idfp": i("idfp"),
        "idfn": i("idfn"),
    }


def write_csv(path, rows):
    with open(path, "w") as f:
        f.write("frame,id,x,y\n")
        for frame, oid, x, y in rows:
            f.write(f"{frame},{oid},{x:.6f},{y:.6f}\n")


def walkers(rng, n, frames, spacing=2.0, speed=(0.5, 1.6), dt=0.1):
    """Ground-truth paths: straight walks with random heading changes."""
    rows = []
    for k in range(n):
        x, y = rng.uniform(0, spacing * n), rng.uniform(-3, 3)
        heading = rng.uniform(-math.pi, math.pi)
        v = rng.uniform(*speed)
        for t in range(frames):
            if rng.random() < 0.05:
                heading += rng.normal(0, 1.2)
            x += v * math.cos(heading) * dt
            y += v * math.sin(heading) * dt
            rows.append((t, k + 1, x, y))
    return rows


def tracker(rng, gt_rows, noise_m, miss=0.0, fp_rate=0.0, fragment=0.0, swap_every=0):
    """A plausible imperfect tracker: noise, misses, false alarms, fragmentation and id swaps."""
    by_frame = {}
    for frame, oid, x, y in gt_rows:
        by_frame.setdefault(frame, []).append((oid, x, y))
    track_of = {}
    next_id = 100
    out = []
    for frame in sorted(by_frame):
        objs = by_frame[frame]
        if swap_every and frame % swap_every == 0 and len(objs) >= 2:
            a, b = rng.choice(len(objs), 2, replace=False)
            oa, ob = objs[a][0], objs[b][0]
            track_of[oa], track_of[ob] = track_of.get(ob), track_of.get(oa)
        for oid, x, y in objs:
            if track_of.get(oid) is None or rng.random() < fragment:
                track_of[oid] = next_id
                next_id += 1
            if rng.random() < miss:
                continue
            out.append((frame, track_of[oid], x + rng.normal(0, noise_m), y + rng.normal(0, noise_m)))
        for _ in range(rng.poisson(fp_rate)):
            out.append((frame, next_id, rng.uniform(-2, 20), rng.uniform(-4, 4)))
            next_id += 1
    return out


def generate(root):
    import numpy as np

    specs = {
        "clean": dict(n=5, frames=60, noise_m=0.04),
        "noisy": dict(n=6, frames=80, noise_m=0.25, miss=0.1, fp_rate=0.5),
        "swaps": dict(n=4, frames=80, noise_m=0.08, swap_every=17, fragment=0.02),
        "crowd": dict(n=12, frames=60, noise_m=0.15, miss=0.05, fp_rate=1.0, fragment=0.01, spacing=0.6),
        "sparse": dict(n=3, frames=50, noise_m=0.1, miss=0.4, fp_rate=0.2),
    }
    for seed, (name, spec) in enumerate(specs.items()):
        rng = np.random.default_rng(1000 + seed)
        spec = dict(spec)
        gt = walkers(rng, spec.pop("n"), spec.pop("frames"), spacing=spec.pop("spacing", 2.0))
        hyp = tracker(rng, gt, **spec)
        if name == "sparse":  # frames with ground truth only, and with hypotheses only
            gt = [r for r in gt if r[0] % 10 != 3]
            hyp = [r for r in hyp if r[0] % 10 != 7]
        d = root / name
        d.mkdir(parents=True, exist_ok=True)
        write_csv(d / "gt.csv", gt)
        write_csv(d / "hyp.csv", hyp)


def main():
    cmd, root = sys.argv[1], Path(sys.argv[2])
    if cmd == "generate":
        generate(root)
    elif cmd == "reference":
        out = {d.name: reference(d) for d in sorted(root.iterdir()) if (d / "gt.csv").exists()}
        text = json.dumps({"gate_m": GATE_M, "fixtures": out}, indent=2, sort_keys=True) + "\n"
        if len(sys.argv) > 3:
            Path(sys.argv[3]).write_text(text)
        else:
            sys.stdout.write(text)
    else:
        sys.exit(f"unknown command {cmd}")


if __name__ == "__main__":
    main()
