#!/usr/bin/env python3
"""Opens a `sol run --record` file with the Python `mcap` package (the reader Foxglove's own
tooling uses) and checks what a viewer needs: every channel with its schema, JSON messages that
parse, a JPEG frame (by its magic bytes) and poses with unit quaternions. Optionally compares
the message counts with the run's report.json `recording` section.

    tools/mcap_check.py RUN.mcap [REPORT.json]

Exit 0 when the file passes, 1 when it does not, 77 (skipped) when the `mcap` package is not
installed (`pip install mcap`, e.g. in a virtualenv).
"""
import base64
import json
import math
import sys

CHANNELS = {
    "/camera/image": "foxglove.CompressedImage",
    "/camera/depth": "foxglove.RawImage",
    "/depth/depth": "foxglove.RawImage",
    "/depth/labels": "foxglove.RawImage",
    "/slam/pose": "foxglove.PoseInFrame",
    "/slam/keyframes": "sol.Keyframe",
    "/adapt/loss": "sol.Loss",
    "/latency": "sol.Latency",
    "/camera/calibration": "foxglove.CameraCalibration",
}


def main() -> int:
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        from mcap.reader import make_reader
    except ImportError:
        print("skipped: the Python mcap package is not installed (pip install mcap)")
        return 77
    failures = []
    counts = {}
    first = {}
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        for topic, schema in CHANNELS.items():
            c = channels.get(topic)
            if c is None:
                failures.append(f"channel {topic} missing")
                continue
            s = summary.schemas[c.schema_id]
            if (s.name, s.encoding, c.message_encoding) != (schema, "jsonschema", "json"):
                failures.append(f"{topic}: {s.name} {s.encoding} {c.message_encoding}")
            json.loads(s.data)
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            body = json.loads(message.data)
            first.setdefault(channel.topic, body)
            if channel.topic == "/slam/pose":
                q = body["pose"]["orientation"]
                norm = math.sqrt(sum(q[k] ** 2 for k in "xyzw"))
                if abs(norm - 1.0) > 1e-6:
                    failures.append(f"pose quaternion norm {norm}")
    image = first.get("/camera/image")
    if image is None:
        failures.append("no frame recorded")
    elif not base64.b64decode(image["data"]).startswith(b"\xff\xd8\xff"):
        failures.append("the first frame is not a JPEG")
    if len(sys.argv) > 2:
        with open(sys.argv[2]) as f:
            rec = json.load(f)["recording"]
        for c in rec["channels"].values():
            if counts.get(c["topic"], 0) != c["recorded"]:
                failures.append(f"{c['topic']}: {counts.get(c['topic'], 0)} messages, report says {c['recorded']}")
    for topic in CHANNELS:
        print(f"{topic:18} {counts.get(topic, 0):6d}")
    for f in failures:
        print("FAIL:", f)
    print("ok" if not failures else f"{len(failures)} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
