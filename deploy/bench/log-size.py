#!/usr/bin/env python3
"""What each channel of a recording costs on disk, in kB per second of recording.

The file's size is measured; its split by channel is estimated, since the writer's chunks mix
channels: each channel's messages (with their MCAP record framing) are compressed alone in
1 MiB zstd chunks at the writer's level, plus the 16-byte message-index entry per message.
Needs python `mcap` and `zstandard` (deploy/test.sh installs them).

Usage: deploy/bench/log-size.py FILE.mcap [ZSTD_LEVEL]"""
import collections
import os
import struct
import sys

import zstandard
from mcap.reader import make_reader

path = sys.argv[1]
level = int(sys.argv[2]) if len(sys.argv) > 2 else 3
streams = collections.defaultdict(bytearray)
counts = collections.Counter()
first = last = None
with open(path, "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
        header = struct.pack("<HIQQ", channel.id, message.sequence, message.log_time, message.publish_time)
        streams[channel.topic] += struct.pack("<BQ", 5, len(header) + len(message.data)) + header + message.data
        counts[channel.topic] += 1
        first = message.log_time if first is None else min(first, message.log_time)
        last = message.log_time if last is None else max(last, message.log_time)
seconds = (last - first) * 1e-9
size = os.path.getsize(path)
print(f"{path}: {size / 1e6:.2f} MB over {seconds:.1f} s of messages: {size / seconds / 1e6:.3f} MB/s")
zstd = zstandard.ZstdCompressor(level=level)
total = 0
print(f"{'channel':32s} {'msgs/s':>8s} {'raw kB/s':>9s} {'est. kB/s':>9s}")
for topic, data in sorted(streams.items()):
    packed = sum(len(zstd.compress(bytes(data[i:i + (1 << 20)]))) for i in range(0, len(data), 1 << 20))
    cost = packed + 16 * counts[topic]
    total += cost
    print(f"{topic:32s} {counts[topic] / seconds:8.0f} {len(data) / seconds / 1e3:9.1f} {cost / seconds / 1e3:9.1f}")
print(f"{'sum of the estimates':32s} {'':8s} {'':9s} {total / seconds / 1e3:9.1f}")
