"""Peer for benches/ingest_throughput.rs: the official Python MCAP reader (mcap 1.6.0 +
mcap-ros2-support 0.6.0) decoding every message of the same file into per-channel arrays, as a
Python pipeline would. Prints `python_decode_seconds <s>`. JSON channels (the bench's
EMGPIPE_BENCH_ENCODING=json) are decoded with the standard library's json.loads.

    python3 ingest_python.py bench.mcap
"""
import json
import sys
import time
from types import SimpleNamespace

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

path = sys.argv[1]
start = time.perf_counter()
counts, emg_stamps, knee, js_stamps = [], [], [], []
with open(path, "rb") as f:
    class JsonDecoderFactory:
        def decoder_for(self, message_encoding, schema):
            if message_encoding != "json":
                return None
            return lambda data: json.loads(data, object_hook=lambda d: SimpleNamespace(**d))

    reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
    for schema, channel, message, decoded in reader.iter_decoded_messages(topics=["/emg/raw", "/joint_states"]):
        stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
        if channel.topic == "/emg/raw":
            counts.append(np.asarray(decoded.counts, dtype=np.int16))
            emg_stamps.append(stamp)
        else:
            knee.append(decoded.position[decoded.name.index("knee")])
            js_stamps.append(stamp)
channels = 6
emg_v = np.concatenate(counts).reshape(-1, channels).T * 0.000152587890625
knee = np.asarray(knee)
elapsed = time.perf_counter() - start
print(f"python: {emg_v.shape[1]} EMG samples per channel, {knee.size} joint states")
print(f"python_decode_seconds {elapsed:.3f}")
