"""Damaged and hostile recordings through ``ibec3 info --json`` (and ``ibec3 calibrate``).

``python scripts/fuzz_recordings.py [--count N] [--seed S] [--calibrate]``: makes N mutated
recordings (truncations, byte flips, header and attribute corruption, wrong dtypes and
shapes, absurd sizes and times, files named as another kind) from the files in
``../shared/data`` and from files it writes, runs each through the command line as a new
user would, and prints every run that does not end as it must: exit status 0 or 2, no
traceback, within 30 s (``info``) or 60 s (``calibrate``), no sensor over 4096 px, no
duration over 1000 s. Not part of ``make test`` (the property tests of
``test/io/test_reader_damage.py`` are); a run of a few hundred inputs takes minutes.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import random
import resource
import struct
import subprocess
import sys
import tempfile

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get('IBEC3_SHARED_DATA', ROOT.parent / 'shared' / 'data'))
IBEC3 = Path(sys.executable).with_name('ibec3')
MEMORY_BYTES = 1536 * 1024 * 1024


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BYTES, MEMORY_BYTES))


def run(args: list[str], timeout: float) -> tuple[int | None, str, str]:
    try:
        done = subprocess.run([str(IBEC3), *args], capture_output=True, text=True,
                              timeout=timeout, preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        return None, '', 'timeout'
    return done.returncode, done.stdout, done.stderr


def seeds(folder: Path) -> list[Path]:
    """Valid recordings of every reader: the shared ones and small ones written here."""
    import h5py
    out = sorted((SHARED / 'real_dvs128_flashing').glob('*.aedat'))[:3]
    rng = np.random.default_rng(0)
    n = 20000
    t_us = np.sort(rng.integers(0, 2_000_000, n))
    x, y, p = rng.integers(0, 346, n), rng.integers(0, 260, n), rng.integers(0, 2, n)
    h5 = folder / 'seed.h5'
    with h5py.File(h5, 'w') as f:
        g = f.create_group('events')
        for name, data in (('x', x.astype(np.uint16)), ('y', y.astype(np.uint16)),
                           ('t', t_us.astype(np.int64)), ('p', p.astype(np.uint8))):
            g.create_dataset(name, data=data, chunks=(4096,))
        g.attrs['width'], g.attrs['height'] = 346, 260
        f['t_offset'] = np.int64(1000)
    out.append(h5)
    from ibec3_ros.io.codecs import encode_evt3
    raw = folder / 'seed.raw'
    raw.write_bytes(b'% evt 3.0\n% format EVT3;height=260;width=346\n% end\n'
                    + encode_evt3(x, y, t_us * 1000, p > 0))
    out.append(raw)
    davis = SHARED / 'real_davis346_libcaer_cmp'
    prophesee = SHARED / 'real_prophesee_evt3'
    out += [f for d in (davis, prophesee) if d.exists() for f in sorted(d.iterdir())
            if f.suffix in ('.mcap', '.db3')]
    try:
        import dv_processing as dv
        path = folder / 'seed.aedat4'
        config = dv.io.MonoCameraWriter.EventOnlyConfig('DAVIS346', (346, 260))
        writer = dv.io.MonoCameraWriter(str(path), config)
        for lo in range(0, 4000, 500):
            store = dv.EventStore()
            for k in range(lo, lo + 500):
                store.push_back(1_700_000_000_000_000 + int(t_us[k]), int(x[k]), int(y[k]),
                                bool(p[k]))
            writer.writeEvents(store)
        del writer
        out.append(path)
    except ImportError:
        pass
    return out


def mutate(seed: Path, rng: random.Random, folder: Path, k: int) -> Path:
    data = bytearray(seed.read_bytes())
    kind = rng.choice(['truncate', 'flip', 'flip', 'zero_run', 'rename'])
    if kind == 'truncate':
        data = data[:rng.randrange(0, len(data))]
    elif kind in ('flip', 'zero_run'):
        for _ in range(rng.choice([1, 2, 5, 20])):
            at = rng.randrange(0, len(data))
            if kind == 'flip':
                data[at] ^= 1 << rng.randrange(8)
            else:
                data[at:at + 8] = bytes(min(8, len(data) - at))
    suffix = rng.choice(['.aedat', '.aedat4', '.raw', '.h5', '.mcap', '.db3']) \
        if kind == 'rename' else seed.suffix
    out = folder / f'm{k:04d}_{kind}{suffix}'
    out.write_bytes(bytes(data))
    return out


def hostile(folder: Path) -> list[Path]:
    """Files of the kinds of the issue's list: hand-made, not random."""
    import h5py
    out = []
    n = 5000
    rng = np.random.default_rng(1)
    base = {'x': rng.integers(0, 346, n).astype(np.uint16),
            'y': rng.integers(0, 260, n).astype(np.uint16),
            't': np.sort(rng.integers(0, 10**6, n)).astype(np.int64),
            'p': rng.integers(0, 2, n).astype(np.uint8)}

    def h5(name, change=None, attrs=(('width', 346), ('height', 260)), root=None):
        path = folder / f'h5_{name}.h5'
        with h5py.File(path, 'w') as f:
            g = f.create_group('events')
            data = dict(base)
            if change:
                data.update(change)
            for key, value in data.items():
                if isinstance(value, str) and value == 'group':
                    g.create_group(key)
                elif isinstance(value, str) and value == 'loop':
                    g[key] = h5py.SoftLink('/events/' + key)
                elif isinstance(value, str) and value == 'dangling':
                    g[key] = h5py.SoftLink('/nowhere')
                else:
                    g.create_dataset(key, data=value)
            for key, value in attrs:
                g.attrs[key] = value
            if root:
                root(f)
        out.append(path)
    h5('p_strings', {'p': np.array([b'on'] * n)})
    h5('width_abc', attrs=(('width', 'abc'), ('height', 260)))
    h5('width_nan', attrs=(('width', np.nan), ('height', 260)))
    h5('width_pair', attrs=(('width', [1, 2]), ('height', 260)))
    h5('width_negative', attrs=(('width', -128), ('height', 260)))
    h5('height_1e30', attrs=(('width', 346), ('height', 1e30)))
    h5('x_beyond', {'x': base['x'] + 1000})
    h5('x_2d', {'x': np.zeros((n, 2), np.uint16)})
    h5('t_2d', {'t': np.zeros((n, 2), np.int64)})
    h5('x_scalar', {'x': np.uint16(3)})
    h5('x_compound', {'x': np.zeros(n, [('a', 'i4'), ('b', 'f4')])})
    h5('x_group', {'x': 'group'})
    h5('x_loop', {'x': 'loop'})
    h5('x_dangling', {'x': 'dangling'})
    for label, value in (('inf', np.inf), ('nan', np.nan)):
        t = base['t'] * 1e-6
        t[n // 2] = value
        h5(f't_{label}', {'t': t})
    t = base['t'].copy()
    t[n // 3] = 2 ** 62
    h5('t_2p62', {'t': t})
    h5('t_offset_array', root=lambda f: f.create_dataset('t_offset', data=[1, 2]))
    h5('t_offset_string', root=lambda f: f.create_dataset('t_offset', data='x'))
    h5('t_offset_group', root=lambda f: f.create_group('t_offset'))
    h5('t_offset_nan', root=lambda f: f.create_dataset('t_offset', data=np.nan))
    path = folder / 'h5_declares_3e9.h5'
    with h5py.File(path, 'w') as f:
        g = f.create_group('events')
        for key in 'xytp':
            g.create_dataset(key, shape=(3_000_000_000,), dtype='i8', chunks=(1 << 16,))
        g.attrs['width'], g.attrs['height'] = 346, 260
    out.append(path)
    for name, header in (('width_huge', 'width=99999999;height=480'),
                         ('w65536', 'width=65536;height=65536'),
                         ('digits', 'width=' + '9' * 40 + ';height=480')):
        path = folder / f'raw_{name}.raw'
        path.write_bytes(f'% evt 3.0\n% format EVT3;{header}\n% end\n'.encode() + bytes(64))
        out.append(path)
    path = folder / 'raw_geometry.raw'
    path.write_bytes(b'% evt 3.0\n% geometry 99999999x99999999\n% end\n' + bytes(64))
    out.append(path)
    from ibec3_ros.io.codecs import encode_evt3
    payload = encode_evt3(base['x'], base['y'], base['t'] * 1000, base['p'] > 0)
    path = folder / 'raw_end_no_newline.raw'
    path.write_bytes(b'% evt 3.0\n% format EVT3;height=260;width=346\n% end' + payload)
    out.append(path)
    for name, stamps in (('random_ff', 'random'), ('alternating_ff', 'alternating')):
        path = folder / f'aedat_{name}.aedat'
        t = (np.arange(n) * 100).astype(np.int64)
        if stamps == 'random':
            t[rng.integers(0, n, 50)] = 0xFFFFFFFF
        else:
            t[1::2] = 0xFFFFFFFF
        body = b''.join(struct.pack('>II', 2 * (k % 128), int(v)) for k, v in enumerate(t))
        path.write_bytes(b'#!AER-DAT2.0\r\n# x\r\n' + body)
        out.append(path)
    return out


def check(path: Path, calibrate: bool) -> list[str]:
    problems = []
    code, stdout, stderr = run(['info', '--json', str(path)], 30)
    if code not in (0, 1, 2):
        problems.append(f'info exit {code}: {stderr.strip().splitlines()[-1:] or stderr}')
    if 'Traceback' in stderr:
        problems.append('info traceback: ' + stderr.strip().splitlines()[-1])
    if code in (0, 1) and stdout:
        for item in json.loads(stdout).get('inputs', []):
            for part in item.get('event_topics', [item]):
                if max(part.get('width', 0), part.get('height', 0)) > 4096:
                    problems.append(f'info accepted a {part["width"]}x{part["height"]} sensor')
                if part.get('duration_s', 0) > 1000:
                    problems.append(f'info reported {part["duration_s"]:.3g} s')
    if calibrate:
        code, _, stderr = run(['calibrate', str(path), '--board', '8x4', '--square', '0.01',
                               '--no-progress', '-o', str(path) + '.yaml'], 60)
        if code not in (0, 2):
            problems.append(f'calibrate exit {code}: {stderr.strip()[-200:]}')
        if 'Traceback' in stderr:
            problems.append('calibrate traceback: ' + stderr.strip().splitlines()[-1])
    return problems


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--count', type=int, default=200, help='random mutations')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--calibrate', action='store_true', help='also run ibec3 calibrate')
    args = parser.parse_args()
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory(prefix='ibec3_fuzz_') as tmp:
        folder = Path(tmp)
        base = seeds(folder)
        inputs = hostile(folder) + [mutate(rng.choice(base), rng, folder, k)
                                    for k in range(args.count)]
        bad = 0
        for path in inputs:
            problems = check(path, args.calibrate)
            if problems:
                bad += 1
                print(f'{path.name}: ' + '; '.join(problems), flush=True)
        print(f'{len(inputs)} inputs, {bad} with problems')
    return 1 if bad else 0


if __name__ == '__main__':
    sys.exit(main())
