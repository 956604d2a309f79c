"""Publish a live event stream at chosen rates, as a camera driver would (best effort).

Usage: python -m benchmarks.stream_publisher POOL.npz TOPIC PHASES

``POOL.npz`` holds pre-encoded EventPacket payloads (see :func:`build_pool`); PHASES is
``FACTOR:SECONDS,...`` where FACTOR picks the payload pool of that many times the base
rate. Each packet gets the current ROS time as its time base and stamp, so the stream
looks live; one line per phase reports what was sent.
"""

from __future__ import annotations

import struct
import sys
import time

import numpy as np

from ibec3_ros.io.cdr import serialize_event_packet
from ibec3_ros.io.codecs import encode_evt3, encode_libcaer_cmp

__all__ = ['build_pool']


def build_pool(events, factors, *, packet_s: float = 0.01, seconds: float = 2.0,
               encoding: str = 'libcaer_cmp') -> dict[str, np.ndarray]:
    """Payloads of ``packet_s`` each carrying ``factor`` x the recording's event rate.

    Packet k at factor f holds the events of f consecutive slices of the recording,
    moved onto one slice's time span and sorted, so the stream keeps its order.
    """
    t_us = np.round(events.t * 1e6).astype(np.int64)
    slice_us = int(round(packet_s * 1e6))
    edges = np.searchsorted(t_us, np.arange(0, t_us[-1], slice_us))
    out = {}
    n_packets = int(seconds / packet_s)
    for f in factors:
        payloads, counts = [], []
        for k in range(n_packets):
            parts = []
            for j in range(f):
                s = (k * f + j) % (len(edges) - 1)
                a, b = edges[s], edges[s + 1]
                parts.append((t_us[a:b] - s * slice_us, a, b))
            rel = np.concatenate([p[0] for p in parts])
            idx = np.concatenate([np.arange(a, b) for _, a, b in parts])
            order = np.argsort(rel, kind='stable')
            rel, idx = rel[order], idx[order]
            x, y, pol = events.x[idx], events.y[idx], events.p[idx] > 0
            if encoding == 'evt3':
                payloads.append(np.frombuffer(encode_evt3(x, y, rel * 1000, pol), np.uint8))
            else:
                payloads.append(np.frombuffer(encode_libcaer_cmp(x, y, rel * 1000, pol,
                                                                 time_base=0), np.uint8))
            counts.append(len(idx))
        out[f'payloads_{f}'] = np.array(payloads, dtype=object)
        out[f'counts_{f}'] = np.array(counts)
    return out


def _offsets(raw: bytes) -> tuple[int, int]:
    """Byte offsets of seq and time_base in an EventPacket serialized with frame id 'cam'."""
    probe = serialize_event_packet(0x0102030405060708, 'cam', 1, 1, 0x1111111111111111,
                                   0x2222222222222222, 'x', b'')
    return probe.index(struct.pack('<Q', 0x1111111111111111)), probe.index(
        struct.pack('<Q', 0x2222222222222222))


def main(argv: list[str]) -> int:
    import rclpy
    from event_camera_msgs.msg import EventPacket
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    pool_path, topic, phases = argv[0], argv[1], argv[2]
    meta = np.load(pool_path, allow_pickle=True)
    width, height, encoding = int(meta['width']), int(meta['height']), str(meta['encoding'])
    packet_s = float(meta['packet_s'])
    rclpy.init()
    node = rclpy.create_node('bench_stream_publisher')
    pub = node.create_publisher(EventPacket, topic, QoSProfile(
        depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT))
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    seq = 0
    try:
        for phase in phases.split(','):
            factor, seconds = phase.split(':')
            payloads = meta[f'payloads_{factor}']
            counts = meta[f'counts_{factor}']
            messages = [bytearray(serialize_event_packet(0, 'cam', width, height, 0, 0,
                                                         encoding, bytes(p)))
                        for p in payloads]
            seq_at, base_at = _offsets(bytes(messages[0]))
            start = time.monotonic()
            sent = events = 0
            while time.monotonic() - start < float(seconds):
                k = sent % len(messages)
                due = start + sent * packet_s
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                msg = messages[k]
                now_ns = time.time_ns()
                struct.pack_into('<iI', msg, 4, *divmod(now_ns, 1_000_000_000))
                struct.pack_into('<Q', msg, seq_at, seq)
                struct.pack_into('<Q', msg, base_at, now_ns // 1000 * 1000)
                pub.publish(bytes(msg))
                seq += 1
                sent += 1
                events += int(counts[k])
            elapsed = time.monotonic() - start
            print(f'PHASE factor {factor}: {sent} packets, {events / elapsed / 1e6:.2f} M '
                  f'events/s for {elapsed:.1f} s', flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
