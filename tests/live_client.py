"""A Foxglove WebSocket (foxglove.websocket.v1) client written from the protocol's specification, with
no agvd code: it connects, checks serverInfo and advertise, subscribes to some topics, decodes every
message with the schema advertised for it, and prints what it received as JSON.

usage: live_client.py URL SECONDS TOPIC...     watch for SECONDS and report per topic
       live_client.py URL churn N              connect and leave N times, rudely and politely
       live_client.py URL stall SECONDS        subscribe to every channel, then read nothing
"""

import base64
import json
import socket
import struct
import sys
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

PROTOCOL = "foxglove.websocket.v1"


def fail(msg):
    print(json.dumps({"error": msg}))
    sys.exit(1)


def message_class(channel):
    if channel["encoding"] != "protobuf" or channel.get("schemaEncoding", "protobuf") != "protobuf":
        fail(f"{channel['topic']}: encoding {channel['encoding']}")
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def hello(ws):
    """The server's first two messages: serverInfo, then advertise. Returns the channels by topic."""
    if ws.subprotocol != PROTOCOL:
        fail(f"the server chose subprotocol {ws.subprotocol!r}")
    info = json.loads(ws.recv(timeout=5))
    if info.get("op") != "serverInfo" or "capabilities" not in info:
        fail(f"first message {info}")
    adv = json.loads(ws.recv(timeout=5))
    if adv.get("op") != "advertise" or not adv.get("channels"):
        fail(f"second message {adv}")
    return {c["topic"]: c for c in adv["channels"]}


def watch(url, seconds, topics):
    with connect(url, subprotocols=[PROTOCOL], max_size=None) as ws:
        channels = hello(ws)
        subs = {}
        for i, topic in enumerate(topics):
            if topic not in channels:
                fail(f"{topic} not advertised: {sorted(channels)}")
            subs[100 + i] = (topic, message_class(channels[topic]))
        ws.send(json.dumps({
            "op": "subscribe",
            "subscriptions": [{"id": sid, "channelId": channels[t]["id"]} for sid, (t, _) in subs.items()],
        }))
        got = {t: {"count": 0, "first_s": None, "last_s": None, "stamps": []} for t in topics}
        ticks, frames_png, children = [], 0, set()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = ws.recv(timeout=max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(data, str):
                op = json.loads(data)
                if op.get("op") == "status" and op.get("level", 0) >= 2:
                    fail(f"server error status: {op}")
                continue
            if data[0] != 0x01 or len(data) < 13:
                fail(f"binary message with opcode {data[0]} and {len(data)} bytes")
            sid, stamp = struct.unpack_from("<IQ", data, 1)
            if sid not in subs:
                fail(f"a message for subscription {sid}, which was never made")
            topic, cls = subs[sid]
            msg = cls.FromString(data[13:])
            g = got[topic]
            now = time.monotonic()
            g["count"] += 1
            g["first_s"] = g["first_s"] or now
            g["last_s"] = now
            g["stamps"].append(stamp)
            if topic == "/agvd/telemetry":
                ticks.append(msg.tick)
            elif topic == "/agvd/camera/image":
                frames_png += msg.format == "png" and msg.data[:4] == b"\x89PNG"
            elif topic == "/tf":
                children.add(msg.child_frame_id)
        out = {}
        for t, g in got.items():
            span = (g["last_s"] - g["first_s"]) if g["count"] > 1 else 0
            out[t] = {
                "count": g["count"],
                "rate_hz": (g["count"] - 1) / span if span > 0 else 0,
                "stamps_increase": all(a <= b for a, b in zip(g["stamps"], g["stamps"][1:])),
            }
        out["ticks_consecutive"] = bool(ticks) and ticks == list(range(ticks[0], ticks[0] + len(ticks)))
        out["frames_png"] = frames_png
        out["tf_children"] = sorted(children)
        print(json.dumps(out))


def churn(url, n):
    host, port = url.removeprefix("ws://").rstrip("/").rsplit(":", 1)
    for i in range(n):
        if i % 3 == 2:
            # Rude: a TCP connection that sends half a handshake and vanishes.
            s = socket.create_connection((host, int(port)), timeout=2)
            s.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")
            s.close()
            continue
        with connect(url, subprotocols=[PROTOCOL], max_size=None) as ws:
            channels = hello(ws)
            if i % 3 == 1:
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": 1, "channelId": channels["/agvd/camera/image"]["id"]},
                    {"id": 2, "channelId": channels["/agvd/telemetry"]["id"]},
                ]}))
                ws.recv(timeout=5)
            # Leaves at once, subscribed or not, without reading what is queued for it.
    print(json.dumps({"churned": n}))


def stall(url, seconds):
    with connect(url, subprotocols=[PROTOCOL], max_size=None) as ws:
        channels = hello(ws)
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": c["id"]} for i, c in enumerate(channels.values())]}))
        time.sleep(seconds)
    print(json.dumps({"stalled_s": seconds}))


if __name__ == "__main__":
    if sys.argv[2] == "churn":
        churn(sys.argv[1], int(sys.argv[3]))
    elif sys.argv[2] == "stall":
        stall(sys.argv[1], float(sys.argv[3]))
    else:
        watch(sys.argv[1], float(sys.argv[2]), sys.argv[3:])
