"""Publish a live event stream at chosen rates, as a camera driver would (best effort).

Usage: python -m benchmarks.stream_publisher POOL.npz TOPIC PHASES

``POOL.npz`` holds pre-encoded EventPacket payloads (see :func:`build_pool`); PHASES is
``NAME:SECONDS,...`` where NAME picks one of its payload sets (a rate). Each packet gets
the current ROS time as stamp and, for the time-based encodings, as time base, so the
stream looks live; evt3's own sensor time is moved on by the pool's length every time
the pool starts over. One line per phase reports what was sent.
"""

from __future__ import annotations

import struct
import sys
import time

import numpy as np

from ibec3_ros.io.cdr import serialize_event_packet
from ibec3_ros.io.codecs import encode_evt3, encode_libcaer_cmp

__all__ = ['build_pool']

# evt3 TIME_HIGH counts 4096 us: a pool whose length is a multiple of it can be replayed
# with shifted TIME_HIGH words only.
_EVT3_HIGH_US = 4096


def build_pool(events, rates_hz: dict[str, float], *, packet_s: float = 0.01,
               seconds: float = 2.56, encoding: str = 'libcaer_cmp', seed: int = 0
               ) -> dict[str, np.ndarray]:
    """Payloads of ``packet_s`` each, one set per name of ``rates_hz`` (events/s).

    Packet k holds the events of the recording's slice k, and as many of the following
    slices (the last one thinned at random) as the rate needs, moved onto slice k's time
    span and sorted, so that the stream keeps its order at any rate.
    """
    rng = np.random.default_rng(seed)
    t_us = np.round(events.t * 1e6).astype(np.int64)
    slice_us = int(round(packet_s * 1e6))
    edges = np.searchsorted(t_us, np.arange(0, t_us[-1], slice_us))
    n_slices = len(edges) - 1
    per_slice = len(events) / n_slices
    n_packets = int(round(seconds / packet_s))
    out = {}
    for name, rate in rates_hz.items():
        factor = rate * packet_s / per_slice
        payloads, counts = [], []
        for k in range(n_packets):
            parts = []
            for j in range(int(np.ceil(factor))):
                s = (k * int(np.ceil(factor)) + j) % n_slices
                a, b = int(edges[s]), int(edges[s + 1])
                idx = np.arange(a, b)
                if j + 1 > factor:   # the last slice, thinned to the fraction left
                    idx = idx[rng.random(idx.size) < factor - j]
                parts.append((t_us[idx] - s * slice_us, idx))
            rel = np.concatenate([p[0] for p in parts])
            idx = np.concatenate([p[1] for p in parts])
            order = np.argsort(rel, kind='stable')
            rel = np.clip(rel[order], 0, slice_us - 1) + k * slice_us
            idx = idx[order]
            x, y, pol = events.x[idx], events.y[idx], events.p[idx] > 0
            if encoding == 'evt3':
                payload = encode_evt3(x, y, rel * 1000, pol)
            else:
                payload = encode_libcaer_cmp(x, y, (rel - k * slice_us) * 1000, pol, time_base=0)
            payloads.append(np.frombuffer(payload, np.uint8))
            counts.append(len(idx))
        out[f'payloads_{name}'] = np.array(payloads, dtype=object)
        out[f'counts_{name}'] = np.array(counts)
    return out


def _offsets() -> tuple[int, int]:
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
    seq_at, base_at = _offsets()
    seq = 0   # packets sent; the pool is walked by it across phases (evt3 time runs on)
    try:
        for phase in phases.split(','):
            name, seconds = phase.split(':')
            payloads = meta[f'payloads_{name}']
            counts = meta[f'counts_{name}']
            messages = [bytearray(serialize_event_packet(0, 'cam', width, height, 0, 0,
                                                         encoding, bytes(p)))
                        for p in payloads]
            header = len(messages[0]) - len(payloads[0])
            n = len(messages)
            high_step = int(round(n * packet_s * 1e6)) // _EVT3_HIGH_US
            start = time.monotonic()
            sent = events = 0
            while time.monotonic() - start < float(seconds):
                k = seq % n
                due = start + sent * packet_s
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                msg = messages[k]
                now_ns = time.time_ns()
                struct.pack_into('<iI', msg, 4, *divmod(now_ns, 1_000_000_000))
                struct.pack_into('<Q', msg, seq_at, seq)
                if encoding == 'evt3':
                    # The pool's sensor time, moved on by whole passes (TIME_HIGH wraps).
                    words = np.frombuffer(msg, '<u2', offset=header, count=len(payloads[k]) // 2)
                    shift = (seq // n) * high_step
                    base = np.frombuffer(payloads[k], '<u2')
                    is_high = (base >> 12) == 8
                    shifted = np.where(is_high, 0x8000 | ((base & 0xFFF) + shift) % 4096, base)
                    words[:] = shifted.astype('<u2')
                else:
                    struct.pack_into('<Q', msg, base_at, now_ns // 1000 * 1000)
                pub.publish(bytes(msg))
                seq += 1
                sent += 1
                events += int(counts[k])
            elapsed = time.monotonic() - start
            print(f'PHASE {name}: {sent} packets, {events / elapsed / 1e6:.2f} M events/s for '
                  f'{elapsed:.1f} s ({events} events)', flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
