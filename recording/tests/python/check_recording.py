"""Independent reader for the logger's integration test.

Decodes EVERY message of an MCAP file with mcap + mcap-ros2-support (ros2msg/CDR), using the
schema texts stored in the file, and prints a JSON summary on stdout: message counts per topic,
schema per topic, the header, metadata, and selected fields of the first and last message of
each topic. Exit code 3 when the packages are missing (the tests install the pinned ones of
requirements.txt into a virtual environment under the target dir).

Usage: python3 check_recording.py FILE.mcap
"""

import json
import struct
import sys

try:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
except ImportError as e:  # pragma: no cover
    print(f"missing Python package ({e}): pip install -r requirements.txt", file=sys.stderr)
    sys.exit(3)


def plain(value):
    """Decoded ROS message -> JSON-able data. Floats become "f64:<IEEE bits as u64>" so the
    Rust side compares them bit for bit (JSON numbers would round)."""
    if isinstance(value, float):
        return "f64:%d" % struct.unpack("<Q", struct.pack("<d", value))[0]
    if isinstance(value, (int, str, bool)) or value is None:
        return value
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return [plain(v) for v in value]
    slots = getattr(value, "__slots__", None)
    if slots:
        return {k: plain(getattr(value, k)) for k in slots}
    if hasattr(value, "__dict__"):
        return {k: plain(v) for k, v in vars(value).items() if not k.startswith("_")}
    return repr(value)


def main(path):
    counts, schemas, first, last = {}, {}, {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            schemas[topic] = schema.name
            record = {
                "log_time": message.log_time,
                "publish_time": message.publish_time,
                "sequence": message.sequence,
                "msg": plain(decoded),
            }
            first.setdefault(topic, record)
            last[topic] = record
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    out = {
        "profile": header.profile,
        "library": header.library,
        "counts": counts,
        "schemas": schemas,
        "statistics_message_count": summary.statistics.message_count if summary else None,
        "metadata": metadata,
        "first": first,
        "last": last,
    }
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
