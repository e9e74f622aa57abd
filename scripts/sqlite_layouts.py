#!/usr/bin/env python3
"""A model of the track history's write pattern in SQLite (BENCHMARKS.md, Load).

Each commit stores 1920 chunk rows of 761 bytes (one per live track, ten
samples of 76 bytes), WAL journal, synchronous=NORMAL, as the server's
writer did before the two tiers. Three layouts; per layout, bytes written to
disk (`write_bytes` of /proc/self/io, after os.sync) and CPU time per commit,
measured over the second half of the commits:

  track-major   WITHOUT ROWID, PRIMARY KEY (track, first): clustered by track
  time+index    rowid order, with an index on (track, first)
  one row       one row per commit holding every track's samples

    python3 scripts/sqlite_layouts.py [commits]     # default 300
"""
import os
import sqlite3
import sys
import tempfile
import time

TRACKS = 1920
ROW_BYTES = 761


def write_bytes():
    with open(f"/proc/{os.getpid()}/io") as f:
        for line in f:
            if line.startswith("write_bytes"):
                return int(line.split()[1])
    raise RuntimeError("no write_bytes in /proc/self/io")


def run(name, schema, insert, commits, folder):
    path = os.path.join(folder, f"{name}.db")
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("pragma journal_mode=wal")
    db.execute("pragma synchronous=normal")
    for statement in schema:
        db.execute(statement)
    blob = os.urandom(ROW_BYTES)
    for k in range(commits):
        if k == commits // 2:
            os.sync()
            w0, t0 = write_bytes(), time.process_time()
        db.execute("begin")
        insert(db, k, blob)
        db.execute("commit")
    os.sync()
    n = commits - commits // 2
    mb = (write_bytes() - w0) / n / 1e6
    ms = (time.process_time() - t0) / n * 1e3
    print(f"{name:12s} {mb:7.2f} MB/commit {ms:6.1f} ms CPU/commit")
    db.close()


def per_track(db, k, blob):
    db.executemany(
        "insert into ch values (?, ?, ?)",
        [(t, k * 1_000_000_000, blob) for t in range(TRACKS)],
    )


def one_row(db, k, blob):
    db.execute("insert into j values (?, ?)", (k, blob * TRACKS))


def main():
    commits = int(sys.argv[1]) if len(sys.argv) > 1 else 300
    with tempfile.TemporaryDirectory() as folder:
        run("track-major", ["create table ch (track int, first int, data blob, "
                            "primary key (track, first)) without rowid"], per_track, commits, folder)
        run("time+index", ["create table ch (track int, first int, data blob)",
                           "create index ch_t on ch (track, first)"], per_track, commits, folder)
        run("one row", ["create table j (seq integer primary key, data blob)"], one_row, commits, folder)


if __name__ == "__main__":
    main()
