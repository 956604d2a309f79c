"""Stream counters merged from parts (offline worker processes), and the countable
reasons of undecodable messages."""

from collections import Counter
from dataclasses import fields

from ibec3_ros.errors import DecodeError
from ibec3_ros.io.decode import StreamCounters, _reason


def counters(offset: int, first, last) -> StreamCounters:
    c = StreamCounters()
    for k, f in enumerate(fields(c)):
        if f.name in ('first_t_ns', 'last_t_ns'):
            continue
        value = getattr(c, f.name)
        if isinstance(value, Counter):
            value.update({f'{f.name}_a': offset + k, 'shared': 1})
        else:
            setattr(c, f.name, offset + k)
    c.first_t_ns, c.last_t_ns = first, last
    return c


def test_add_sums_every_count_and_spans_both_times():
    a, b = counters(10, 500, 900), counters(100, 300, 700)
    a.add(b)
    for k, f in enumerate(fields(a)):
        value = getattr(a, f.name)
        if f.name == 'first_t_ns':
            assert value == 300
        elif f.name == 'last_t_ns':
            assert value == 900
        elif isinstance(value, Counter):
            assert value == Counter({f'{f.name}_a': 110 + 2 * k, 'shared': 2})
        else:
            assert value == 110 + 2 * k, f.name


def test_add_with_unknown_times_on_either_side():
    a, b = StreamCounters(), counters(0, 300, 700)
    a.add(b)
    assert (a.first_t_ns, a.last_t_ns) == (300, 700)
    b.add(StreamCounters())
    assert (b.first_t_ns, b.last_t_ns) == (300, 700)
    c = counters(0, 100, 200)
    c.add(counters(0, 50, 900))
    assert (c.first_t_ns, c.last_t_ns) == (50, 900)


def test_reasons_drop_numbers_and_stay_short():
    assert _reason(DecodeError('payload of 17 bytes at offset -3')) == \
        'payload of N bytes at offset N'
    assert _reason(DecodeError('x' * 300)) == 'x' * 100
    assert _reason(DecodeError('no numbers')) == 'no numbers'
