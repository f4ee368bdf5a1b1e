"""Decodes every message of an MCAP file with mcap-ros2-support (the ROS 2 CDR decoder of the
MCAP project, no ROS installed) and prints one JSON line per message: topic, log time, schema
name and the decoded fields. tests/tests/mcap_ros2.rs compares them with balanced's own reading."""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def plain(value):
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, "__slots__"):
        return {k: plain(getattr(value, k)) for k in value.__slots__}
    return value


with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
        line = {
            "topic": channel.topic,
            "log_time": message.log_time,
            "schema": schema.name,
            "msg": plain(decoded),
        }
        print(json.dumps(line, allow_nan=False))
