"""An independent reader of an agvd recording: the Python `mcap` package and `protobuf`, decoding every
message with the schemas the file itself carries (no agvd code). Checks every channel against the
run's telemetry CSV and config, prints one line per channel, and exits 1 on the first disagreement.

usage: recording_read.py RECORDING.mcap TELEMETRY.csv
"""

import csv
import math
import sys
import tomllib

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def message_class(schema):
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def same(cell, msg, field):
    """Whether a CSV cell and a protobuf field hold the same value (empty cell: absent field)."""
    kind = field.type
    present = msg.HasField(field.name) if field.has_presence else True
    if cell == "":
        return not present
    if not present:
        return False
    value = getattr(msg, field.name)
    if kind == field.TYPE_BOOL:
        return cell == ("1" if value else "0")
    if kind == field.TYPE_UINT64:
        return int(cell) == value
    want = float(cell)
    return (math.isnan(want) and math.isnan(value)) or want == value


def main(path, csv_path):
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        fail("the telemetry CSV has no rows")
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section: the file was not finished")
        by_topic = {}
        classes = {}
        for schema, channel, message in reader.iter_messages():
            if channel.id not in classes:
                if channel.message_encoding != "protobuf" or schema.encoding != "protobuf":
                    fail(f"{channel.topic}: encoding {channel.message_encoding}/{schema.encoding}")
                classes[channel.id] = (schema.name, message_class(schema))
            name, cls = classes[channel.id]
            by_topic.setdefault(channel.topic, (name, []))[1].append(
                (message.log_time, message.sequence, cls.FromString(message.data))
            )
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    print(f"library: {header.library!r}; chunks: {len(summary.chunk_indexes)}")
    for topic, (name, msgs) in sorted(by_topic.items()):
        print(f"channel {topic}: {name}, {len(msgs)} messages")
    want_topics = {
        "/agvd/robot/rx": "agvd.RobotBytes",
        "/agvd/robot/tx": "agvd.RobotBytes",
        "/agvd/camera/image": "foxglove.CompressedImage",
        "/agvd/sim/truth": "agvd.Truth",
        "/agvd/telemetry": "agvd.Telemetry",
        "/agvd/estimate/sonar": "agvd.Estimate",
        "/agvd/estimate/vision": "agvd.Estimate",
        "/agvd/estimate/flow": "agvd.Estimate",
        "/agvd/estimate/fused": "agvd.Estimate",
        "/agvd/command": "agvd.Command",
        "/agvd/sonar/ranges": "agvd.SonarRanges",
        "/agvd/camera/annotations": "foxglove.ImageAnnotations",
        "/tf": "foxglove.FrameTransform",
        "/agvd/log": "foxglove.Log",
        "/agvd/scene": "foxglove.SceneUpdate",
    }
    for topic, name in want_topics.items():
        if topic not in by_topic:
            fail(f"no messages on {topic}")
        if by_topic[topic][0] != name:
            fail(f"{topic} has schema {by_topic[topic][0]}, want {name}")
    declared = {c.topic for c in summary.channels.values()}
    for topic in declared:
        if summary.statistics.channel_message_counts.get(
            next(i for i, c in summary.channels.items() if c.topic == topic), 0
        ) != len(by_topic.get(topic, ("", []))[1]):
            fail(f"{topic}: the summary's count disagrees with the messages read")

    # The config, as metadata and attachment.
    if metadata.get("agvd", {}).get("format") != "1":
        fail(f"agvd metadata: {metadata.get('agvd')}")
    cfg = tomllib.loads(attachments["config.toml"].decode())
    # Every leaf of the attached config is a `config` metadata entry under its dotted path, and the
    # entry's value is that leaf (read back as TOML), with nothing else in the record.
    leaves = {}
    def flatten(prefix, v):
        if isinstance(v, dict):
            for k, x in v.items():
                flatten(f"{prefix}.{k}" if prefix else k, x)
        else:
            leaves[prefix] = v
    flatten("", cfg)
    meta_cfg = metadata.get("config", {})
    if set(meta_cfg) != set(leaves):
        fail(f"config metadata keys differ from the attachment's: "
             f"{sorted(set(meta_cfg) ^ set(leaves))[:5]}")
    for k, v in leaves.items():
        got = meta_cfg[k] if isinstance(v, str) else tomllib.loads(f"x = {meta_cfg[k]}")["x"]
        if got != v:
            fail(f"config metadata {k} = {meta_cfg[k]!r}, the attachment says {v!r}")

    # Telemetry: one message per CSV row, field for field, the first and the last compared whole.
    _, tele = by_topic["/agvd/telemetry"]
    if len(tele) != len(rows):
        fail(f"{len(tele)} telemetry messages for {len(rows)} CSV rows")
    fields = tele[0][2].DESCRIPTOR.fields
    if [f.name for f in fields] != list(rows[0].keys()):
        fail("the Telemetry fields are not the CSV columns in order")
    for i in (0, len(rows) - 1):
        for fd in fields:
            if not same(rows[i][fd.name], tele[i][2], fd):
                fail(f"telemetry row {i} column {fd.name}: CSV {rows[i][fd.name]!r}, "
                     f"message {getattr(tele[i][2], fd.name)!r}")
    ticks = [m.tick for _, _, m in tele]
    if ticks != [int(r["tick"]) for r in rows]:
        fail("the telemetry messages' ticks are not the CSV's")
    print(f"telemetry: {len(tele)} rows agree; first time_s {tele[0][2].time_s}, "
          f"last {tele[-1][2].time_s}")

    # Truth: every row's truth is one of the recorded samples, the first row's is the first sample.
    _, truth = by_topic["/agvd/sim/truth"]
    samples = {(m.lateral_m, m.heading_rad, m.along_m) for _, _, m in truth}
    for r in rows:
        if r["true_lateral_m"] == "":
            continue
        key = (float(r["true_lateral_m"]), float(r["true_heading_rad"]), float(r["true_along_m"]))
        if key not in samples:
            fail(f"tick {r['tick']}: its truth {key} is no recorded truth sample")
    first = truth[0][2]
    if (first.lateral_m, first.heading_rad, first.along_m) != (
        float(rows[0]["true_lateral_m"]), float(rows[0]["true_heading_rad"]),
        float(rows[0]["true_along_m"])):
        fail("the first truth sample is not the first row's truth")
    last_t = float(rows[-1]["time_s"]) * 1e9
    if truth[-1][0] < last_t - 50e6:
        fail("the truth ends before the last telemetry row")
    print(f"truth: {len(truth)} samples; every row's truth among them")

    # Camera: PNGs of the configured size, in sequence, about fps per second.
    _, frames = by_topic["/agvd/camera/image"]
    w, h = cfg["vision"]["camera"]["image_width_px"], cfg["vision"]["camera"]["image_height_px"]
    for log_time, seq, m in (frames[0], frames[-1]):
        if m.format != "png" or m.data[:8] != b"\x89PNG\r\n\x1a\n":
            fail(f"frame {seq}: not a PNG ({m.format})")
        iw, ih = int.from_bytes(m.data[16:20], "big"), int.from_bytes(m.data[20:24], "big")
        if (iw, ih) != (w, h):
            fail(f"frame {seq}: {iw}x{ih}, the config says {w}x{h}")
    if [s for _, s, _ in frames] != list(range(len(frames))):
        fail("the frames' sequence numbers are not 0, 1, 2, ...")
    span = float(rows[-1]["time_s"]) + cfg["run"]["tick_ms"] / 1000
    want = span * cfg["camera"]["fps"]
    if abs(len(frames) - want) > 2:
        fail(f"{len(frames)} frames in {span} s at {cfg['camera']['fps']} fps")
    print(f"camera: {len(frames)} frames of {w}x{h}, first stamp "
          f"{frames[0][2].timestamp.seconds}.{frames[0][2].timestamp.nanos:09d}")

    # The robot's bytes: P2OS packets (0xFA 0xFB) both ways; agvd opens with SYNC0.
    rx = b"".join(m.data for _, _, m in by_topic["/agvd/robot/rx"][1])
    tx = b"".join(m.data for _, _, m in by_topic["/agvd/robot/tx"][1])
    if tx[:6] != bytes([0xFA, 0xFB, 3, 0, 0, 0]):
        fail(f"the first bytes written are not SYNC0: {tx[:6].hex()}")
    if rx[:2] != bytes([0xFA, 0xFB]) or rx.count(bytes([0xFA, 0xFB])) < len(rows):
        fail("the bytes read are not a stream of P2OS packets")
    print(f"robot: {len(rx)} bytes read, {len(tx)} bytes written")
    # Each stage's estimate and the commands: one message per tick, the CSV's values.
    columns = {
        "/agvd/estimate/sonar": {"lateral_m": "sonar_lateral_m", "heading_rad": "sonar_heading_rad",
                                 "lateral_var_m2": "sonar_lateral_var_m2", "fresh": "sonar_fresh",
                                 "age_ms": "sonar_age_ms"},
        "/agvd/estimate/vision": {"lateral_m": "vision_lateral_m", "heading_rad": "vision_heading_rad",
                                  "pitch_rad": "vision_pitch_rad", "fresh": "vision_fresh"},
        "/agvd/estimate/flow": {"flow_left_m_s": "flow_left_m_s", "flow_right_m_s": "flow_right_m_s",
                                "fresh": "flow_fresh"},
        "/agvd/estimate/fused": {"lateral_m": "fused_lateral_m", "heading_rad": "fused_heading_rad",
                                 "heading_var_rad2": "fused_heading_var_rad2"},
        "/agvd/command": {"omega_cmd_rad_s": "omega_cmd_rad_s", "speed_cmd_m_s": "speed_cmd_m_s",
                          "omega_flow_rad_s": "omega_flow_rad_s", "weight_flow": "weight_flow",
                          "saturated": "saturated", "stop": "stop"},
    }
    for topic, cols in columns.items():
        _, msgs = by_topic[topic]
        if len(msgs) != len(rows):
            fail(f"{topic}: {len(msgs)} messages for {len(rows)} rows")
        for i in range(len(rows)):
            m = msgs[i][2]
            for f, col in cols.items():
                fd = m.DESCRIPTOR.fields_by_name[f]
                cell = rows[i][col]
                if fd.type == fd.TYPE_BOOL and cell == "0" and not m.HasField(f):
                    continue  # false is the default: absent
                if not same(cell, m, fd):
                    fail(f"{topic} row {i} {f}: CSV {col}={cell!r}, message {getattr(m, f)!r}")
        print(f"{topic}: {len(msgs)} messages agree with the CSV")

    # The robot in the corridor: the true pose every tick (y = -lateral, yaw = -heading).
    _, tfs = by_topic["/tf"]
    true_tf = [m for _, _, m in tfs if m.child_frame_id == "robot"]
    if len(true_tf) != len(rows) or any(m.parent_frame_id != "corridor" for m in true_tf):
        fail(f"{len(true_tf)} true transforms for {len(rows)} rows")
    for i in (0, len(rows) - 1):
        t, r = true_tf[i], rows[i]
        yaw = 2 * math.atan2(t.rotation.z, t.rotation.w)
        if (t.translation.x, t.translation.y) != (float(r["true_along_m"]), -float(r["true_lateral_m"])) \
                or abs(yaw + float(r["true_heading_rad"])) > 1e-12:
            fail(f"tf row {i}: {t} vs the CSV's truth")
    est_tf = [m for _, _, m in tfs if m.child_frame_id == "robot_estimate"]
    fused = [r for r in rows if r["fused_lateral_m"] != ""]
    if len(est_tf) != len(fused) or (fused and est_tf[-1].translation.y != -float(fused[-1]["fused_lateral_m"])):
        fail("the estimate's transforms are not the fused estimates")
    print(f"/tf: {len(true_tf)} true poses and {len(est_tf)} estimated ones agree with the CSV")

    # The overlay: one per frame, with the vanishing point inside the image where vision was valid.
    _, ann = by_topic["/agvd/camera/annotations"]
    if len(ann) != len(frames):
        fail(f"{len(ann)} annotations for {len(frames)} frames")
    with_lines = 0
    for _, _, a in ann:
        for c in a.circles:
            if not (0 <= c.position.x <= w and -h <= c.position.y <= 2 * h):
                fail(f"vanishing point {c.position} far outside the {w}x{h} image")
        with_lines += any(p.type == 4 and len(p.points) == 4 for p in a.points)
    valid = sum(r["vision_new"] == "1" and r["vision_lateral_m"] != "" for r in rows)
    if with_lines < valid:
        fail(f"{with_lines} overlays with lines, {valid} ticks fused new vision posture")
    print(f"annotations: {len(ann)}, {with_lines} with both lines")

    # Sonar: 16 ranges per SIP, in metres.
    _, sonar = by_topic["/agvd/sonar/ranges"]
    if any(len(m.range_m) != 16 for _, _, m in sonar):
        fail("a sonar message without 16 ranges")
    finite = [x for _, _, m in sonar for x in m.range_m if not math.isnan(x)]
    if not finite or not all(0 < x < 6 for x in finite):
        fail(f"sonar ranges out of the robot's 0..5 m: {finite[:5]}")
    print(f"sonar: {len(sonar)} SIPs")

    # The scene: the corridor's walls as wide apart as the config says, the robot's body in its frames,
    # published again every second of run time.
    _, scene = by_topic["/agvd/scene"]
    width, length = cfg["world"]["corridor"]["width_m"], cfg["world"]["corridor"]["length_m"]
    walls = [e for e in scene[0][2].entities if e.id == "walls"][0]
    ys = sorted(c.pose.position.y for c in walls.cubes)
    gap = ys[1] - ys[0] - walls.cubes[0].size.y
    if walls.frame_id != "corridor" or abs(gap - width) > 1e-9 or walls.cubes[0].size.x != length:
        fail(f"walls {ys} for a corridor {width} m wide, {length} m long")
    if sorted(e.frame_id for e in scene[0][2].entities if e.frame_locked) != ["robot", "robot_estimate"]:
        fail("the robot's body is not in its frames")
    if abs(len(scene) - span) > 1.5:
        fail(f"{len(scene)} scene updates in {span} s")
    print(f"scene: {len(scene)} updates, walls {width} m apart")

    # The log: agvd's own start message at INFO, the simulator's close last.
    _, logs = by_topic["/agvd/log"]
    if not any(m.message.startswith("agvd starting ") and m.level == 2 for _, _, m in logs) \
            or not logs[-1][2].message.startswith("emulator: closed by the client"):
        fail(f"no 'agvd starting' INFO log among {[m.message for _, _, m in logs]}")
    print(f"log: {len(logs)} messages")

    with open(csv_path, "rb") as f:
        if attachments["telemetry.csv"] != f.read():
            fail("the attached telemetry.csv differs from the run's CSV")
    print("OK")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
