"""Writes simulator output as ROS bags with the `rosbags` library (a peer
implementation of the formats), for corridor's bag reader to read back.

Usage: write_bags.py INPUT.json OUT_DIR [--only NAME[,NAME]]

INPUT.json (written by tests/bags.rs from `corridor-sim` frames):
  {"node": "node_a", "lidar_frame": ..., "rings": R,
   "frames": [{"stamp_ns", "points": "FILE",
               "boxes": [{"class_id", "label", "score", "box": [x0, y0, x1, y1]}]}],
  FILE (beside INPUT.json): packed little-endian records x y z intensity (f32) ring (u16) time (f32, s)
   "camera": {"frame_id", "width", "height", "k", "d", "r", "p"},
   "tf_static": [{"parent", "child", "t": [x, y, z], "q": [x, y, z, w]}]}

OUT_DIR gets four bags, each with a different point layout and detection type:
  ros1.bag          ROS 1, LZ4 chunks (ros1_bz2.bag: the same, bz2); Velodyne layout (x y z intensity f32, ring u16, time f32, 22 B,
                    unorganized); vision_msgs 1.x Detection2DArray (int64 id, center x/y)
  ros1.mcap         the ROS 1 bag's messages in MCAP (ros1msg schemas), as `mcap convert` writes them
  ros2_mcap/        rosbag2 version 9, MCAP; Ouster-like layout (x y z, pad, intensity f32,
                    t u32 ns, ring u16 numbered top-down, 48 B), organized in 4 rows with row
                    padding and NaN filler; vision_msgs 4.x (hypothesis.class_id, center.position)
  ros2_sqlite3/     rosbag2 version 9, sqlite3; big-endian float64 x y z only (no ring);
                    jsk_recognition_msgs BoundingBoxArray (top-left + width/height)
  ros2_humble_sqlite3/  the same as ros2_sqlite3, with its message_definitions table emptied,
                    as rosbag2 before Iron writes it (no definitions in the bag)
Prints a JSON summary: the layouts and counts written.
"""

import json
import math
import shutil
import sqlite3
import sys
from pathlib import Path

import numpy as np
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

VISION_ROS1 = {
    "vision_msgs/msg/Detection2DArray": "Header header\nDetection2D[] detections\n",
    "vision_msgs/msg/Detection2D": "Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\nsensor_msgs/Image source_img\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "int64 id\nfloat64 score\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox2D": "geometry_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    # Not in rosbags' Noetic store.
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
}
VISION_ROS2 = {
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nDetection2D[] detections\n",
    "vision_msgs/msg/Detection2D": "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox2D bbox\nstring id\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
}
JSK_ROS2 = {
    "jsk_recognition_msgs/msg/BoundingBoxArray": "std_msgs/Header header\nBoundingBox[] boxes\n",
    "jsk_recognition_msgs/msg/BoundingBox": "std_msgs/Header header\ngeometry_msgs/Pose pose\ngeometry_msgs/Vector3 dimensions\nfloat32 value\nuint32 label\n",
}

F32, U16, U32, F64 = 7, 4, 6, 8


def store(kind, extra):
    ts = get_typestore(kind)
    types = {}
    for name, text in extra.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


def stamp(ts, ns):
    return ts.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(ts, ns, frame_id, ros1):
    H = ts.types["std_msgs/msg/Header"]
    if ros1:
        return H(seq=0, stamp=stamp(ts, ns), frame_id=frame_id)
    return H(stamp=stamp(ts, ns), frame_id=frame_id)


def cloud(ts, ns, frame_id, layout, fr, rings, ros1):
    n = len(fr["x"])
    if layout == "velodyne":
        dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("ring", "<u2"), ("time", "<f4")])
        arr = np.zeros(n, dtype=dt)
        for k in ("x", "y", "z", "intensity", "ring", "time"):
            arr[k] = fr[k]
        fields = [("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("intensity", 12, F32), ("ring", 16, U16), ("time", 18, F32)]
        height, width, big, data = 1, n, False, arr.tobytes()
        step, row_step = dt.itemsize, dt.itemsize * n
    elif layout == "ouster":
        dt = np.dtype({"names": ["x", "y", "z", "intensity", "t", "ring"],
                       "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2"],
                       "offsets": [0, 4, 8, 16, 20, 26], "itemsize": 48})
        height = 4
        width = math.ceil(n / height)
        arr = np.zeros(height * width, dtype=dt)
        for k in ("x", "y", "z", "intensity"):
            arr[k][:n] = fr[k]
            if k != "intensity":
                arr[k][n:] = np.nan
        arr["t"][:n] = np.round(np.asarray(fr["time"], dtype=np.float64) * 1e9).astype(np.uint32)
        arr["ring"][:n] = rings - 1 - np.asarray(fr["ring"], dtype=np.int64)
        pad = 8
        step, row_step = 48, 48 * width + pad
        rows = arr.reshape(height, width)
        data = b"".join(r.tobytes() + b"\xab" * pad for r in rows)
        fields = [("x", 0, F32), ("y", 4, F32), ("z", 8, F32), ("intensity", 16, F32), ("t", 20, U32), ("ring", 26, U16)]
        big = False
    elif layout == "xyz64be":
        dt = np.dtype([("x", ">f8"), ("y", ">f8"), ("z", ">f8")])
        arr = np.zeros(n, dtype=dt)
        for k in ("x", "y", "z"):
            arr[k] = np.asarray(fr[k], dtype=np.float32).astype(np.float64)
        fields = [("x", 0, F64), ("y", 8, F64), ("z", 16, F64)]
        height, width, big, data = 1, n, True, arr.tobytes()
        step, row_step = 24, 24 * n
    else:
        raise ValueError(layout)
    PF = ts.types["sensor_msgs/msg/PointField"]
    return ts.types["sensor_msgs/msg/PointCloud2"](
        header=header(ts, ns, frame_id, ros1), height=height, width=width,
        fields=[PF(name=a, offset=o, datatype=d, count=1) for a, o, d in fields],
        is_bigendian=big, point_step=step, row_step=row_step,
        data=np.frombuffer(data, dtype=np.uint8), is_dense=(layout != "ouster"))


def camera_info(ts, ns, cam, ros1):
    CI = ts.types["sensor_msgs/msg/CameraInfo"]
    ROI = ts.types["sensor_msgs/msg/RegionOfInterest"]
    f = lambda v: np.asarray(v, dtype=np.float64)
    kw = dict(header=header(ts, ns, cam["frame_id"], ros1), height=cam["height"], width=cam["width"],
              distortion_model="plumb_bob", binning_x=0, binning_y=0,
              roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    if ros1:
        kw.update(D=f(cam["d"]), K=f(cam["k"]), R=f(cam["r"]), P=f(cam["p"]))
    else:
        kw.update(d=f(cam["d"]), k=f(cam["k"]), r=f(cam["r"]), p=f(cam["p"]))
    return CI(**kw)


def tf_message(ts, ns, transforms, ros1):
    T = ts.types
    out = []
    for tr in transforms:
        out.append(T["geometry_msgs/msg/TransformStamped"](
            header=header(ts, ns, tr["parent"], ros1), child_frame_id=tr["child"],
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=tr["t"][0], y=tr["t"][1], z=tr["t"][2]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=tr["q"][0], y=tr["q"][1], z=tr["q"][2], w=tr["q"][3]))))
    return T["tf2_msgs/msg/TFMessage"](transforms=out)


def pose_cov(ts):
    T = ts.types
    return T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        covariance=np.zeros(36, dtype=np.float64))


def detections_ros1(ts, ns, frame_id, boxes):
    T = ts.types
    img = T["sensor_msgs/msg/Image"](header=header(ts, ns, frame_id, True), height=0, width=0, encoding="",
                                     is_bigendian=0, step=0, data=np.zeros(0, dtype=np.uint8))
    dets = []
    for b in boxes:
        x0, y0, x1, y1 = b["box"]
        dets.append(T["vision_msgs/msg/Detection2D"](
            header=header(ts, ns, frame_id, True),
            results=[T["vision_msgs/msg/ObjectHypothesisWithPose"](id=b["label"], score=b["score"], pose=pose_cov(ts)),
                     T["vision_msgs/msg/ObjectHypothesisWithPose"](id=99, score=b["score"] / 2, pose=pose_cov(ts))],
            bbox=T["vision_msgs/msg/BoundingBox2D"](
                center=T["geometry_msgs/msg/Pose2D"](x=(x0 + x1) / 2, y=(y0 + y1) / 2, theta=0.0),
                size_x=x1 - x0, size_y=y1 - y0),
            source_img=img))
    return T["vision_msgs/msg/Detection2DArray"](header=header(ts, ns, frame_id, True), detections=dets)


def detections_ros2(ts, ns, frame_id, boxes):
    T = ts.types
    dets = []
    for b in boxes:
        x0, y0, x1, y1 = b["box"]
        dets.append(T["vision_msgs/msg/Detection2D"](
            header=header(ts, ns, frame_id, False),
            results=[T["vision_msgs/msg/ObjectHypothesisWithPose"](
                hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id=b["class_id"], score=b["score"]),
                pose=pose_cov(ts))],
            bbox=T["vision_msgs/msg/BoundingBox2D"](
                center=T["vision_msgs/msg/Pose2D"](position=T["vision_msgs/msg/Point2D"](x=(x0 + x1) / 2, y=(y0 + y1) / 2), theta=0.0),
                size_x=x1 - x0, size_y=y1 - y0),
            id=""))
    return T["vision_msgs/msg/Detection2DArray"](header=header(ts, ns, frame_id, False), detections=dets)


def jsk_boxes(ts, ns, frame_id, boxes):
    T = ts.types
    out = []
    for b in boxes:
        x0, y0, x1, y1 = b["box"]
        out.append(T["jsk_recognition_msgs/msg/BoundingBox"](
            header=header(ts, ns, frame_id, False),
            pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x0, y=y0, z=0.0),
                                             orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            dimensions=T["geometry_msgs/msg/Vector3"](x=x1 - x0, y=y1 - y0, z=0.0),
            value=b["score"], label=b["label"]))
    return T["jsk_recognition_msgs/msg/BoundingBoxArray"](header=header(ts, ns, frame_id, False), boxes=out)


def topics(node):
    return {"points": f"/{node}/lidar/points", "info": f"/{node}/cam0/camera_info",
            "det": f"/{node}/cam0/detections", "tf": "/tf", "tf_static": "/tf_static"}


def write_all(inp, add, ser, ros1, layout, det_kind, ts):
    node, frames, cam = inp["node"], inp["frames"], inp["camera"]
    top = topics(node)
    det_type = {"ros1": "vision_msgs/msg/Detection2DArray", "ros2": "vision_msgs/msg/Detection2DArray",
                "jsk": "jsk_recognition_msgs/msg/BoundingBoxArray"}[det_kind]
    conns = {
        "tf_static": add(top["tf_static"], "tf2_msgs/msg/TFMessage"),
        "tf": add(top["tf"], "tf2_msgs/msg/TFMessage"),
        "info": add(top["info"], "sensor_msgs/msg/CameraInfo"),
        "points": add(top["points"], "sensor_msgs/msg/PointCloud2"),
        "det": add(top["det"], det_type),
    }
    t0 = frames[0]["stamp_ns"]
    out = []
    out.append((conns["tf_static"], t0, ser(tf_message(ts, t0, inp["tf_static"], ros1), "tf2_msgs/msg/TFMessage")))
    for fr in frames:
        ns = fr["stamp_ns"]
        out.append((conns["tf"], ns, ser(tf_message(ts, ns, inp["tf_static"][:1], ros1), "tf2_msgs/msg/TFMessage")))
        out.append((conns["points"], ns, ser(cloud(ts, ns, inp["lidar_frame"], layout, fr, inp["rings"], ros1), "sensor_msgs/msg/PointCloud2")))
        out.append((conns["info"], ns, ser(camera_info(ts, ns, cam, ros1), "sensor_msgs/msg/CameraInfo")))
        det = {"ros1": detections_ros1, "ros2": detections_ros2, "jsk": jsk_boxes}[det_kind](ts, ns, cam["frame_id"], fr["boxes"])
        out.append((conns["det"], ns, ser(det, det_type)))
    return out


POINT = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("ring", "<u2"), ("time", "<f4")])


def main():
    src = Path(sys.argv[1])
    inp = json.loads(src.read_text())
    for fr in inp["frames"]:
        arr = np.fromfile(src.parent / fr["points"], dtype=POINT)
        for k in POINT.names:
            fr[k] = arr[k]
    only = None
    if len(sys.argv) > 4 and sys.argv[3] == "--only":
        only = set(sys.argv[4].split(","))
    out_dir = Path(sys.argv[2])
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = {}

    want = lambda name: only is None or name in only
    ts1 = store(Stores.ROS1_NOETIC, VISION_ROS1)
    # Chunks compressed as `rosbag record --lz4` and `--bz2`.
    for name, fmt in [("ros1.bag", Writer1.CompressionFormat.LZ4), ("ros1_bz2.bag", Writer1.CompressionFormat.BZ2)]:
        path = out_dir / name
        if not want(name):
            continue
        if path.exists():
            path.unlink()
        w = Writer1(path)
        w.set_compression(fmt)
        w.open()
        msgs = write_all(inp, lambda t, ty: w.add_connection(t, ty, typestore=ts1), ts1.serialize_ros1,
                         True, "velodyne", "ros1", ts1)
        for c, t, d in msgs:
            w.write(c, t, d)
        w.close()
        summary[name] = len(msgs)

    # ROS 1 messages in MCAP (ros1msg schemas, ros1 encoding), as `mcap convert run.bag run.mcap` writes
    # them: the `mcap` library's writer, rosbags' ROS 1 serialization and definitions.
    if want("ros1.mcap"):
        path = out_dir / "ros1.mcap"
        with open(path, "wb") as f:
            mw = McapWriter(f)
            mw.start(profile="ros1")
            def add(topic, ty):
                text, _ = ts1.generate_msgdef(ty)
                schema = mw.register_schema(ty.replace("/msg/", "/"), "ros1msg", text.encode())
                return mw.register_channel(topic, "ros1", schema)
            msgs = write_all(inp, add, ts1.serialize_ros1, True, "velodyne", "ros1", ts1)
            for c, t, d in msgs:
                mw.add_message(c, log_time=t, data=bytes(d), publish_time=t)
            mw.finish()
        summary["ros1.mcap"] = len(msgs)

    ts2 = store(Stores.ROS2_HUMBLE, {**VISION_ROS2, **JSK_ROS2})
    for name, plugin, layout, det in [("ros2_mcap", StoragePlugin.MCAP, "ouster", "ros2"),
                                      ("ros2_sqlite3", StoragePlugin.SQLITE3, "xyz64be", "jsk")]:
        if not want(name):
            continue
        path = out_dir / name
        if path.exists():
            shutil.rmtree(path)
        with Writer2(path, version=9, storage_plugin=plugin) as w:
            msgs = write_all(inp, lambda t, ty: w.add_connection(t, ty, typestore=ts2), ts2.serialize_cdr,
                             False, layout, det, ts2)
            for c, t, d in msgs:
                w.write(c, t, d)
        summary[name] = len(msgs)

    humble = out_dir / "ros2_humble_sqlite3"
    if not (want("ros2_humble_sqlite3") and "ros2_sqlite3" in summary):
        print(json.dumps(summary))
        return
    if humble.exists():
        shutil.rmtree(humble)
    shutil.copytree(out_dir / "ros2_sqlite3", humble)
    db = next(humble.glob("*.db3"))
    with sqlite3.connect(db) as con:
        con.execute("DELETE FROM message_definitions")
    summary["ros2_humble_sqlite3"] = summary["ros2_sqlite3"]
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
