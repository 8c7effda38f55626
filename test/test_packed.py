"""Packed (serialized messages left in their buffers) behaves as the list of their bytes, and
the vectorised decoder reads it as it reads that list."""

from __future__ import annotations

import numpy as np

from fayet_ros.bag import cdr
from fayet_ros.bag.packed import Packed, concat, lengths_of


def packed_of(messages: list[bytes], rng: np.random.Generator, nbufs: int) -> Packed:
    """The messages scattered over nbufs buffers, with other bytes between them (as the
    records of MCAP chunks hold them), in runs of one buffer."""
    bufs = [bytearray(rng.integers(0, 256, 7).astype(np.uint8).tobytes()) for _ in range(nbufs)]
    which, starts = [], []
    for i, m in enumerate(messages):
        b = min(i * nbufs // len(messages), nbufs - 1)
        if rng.random() < 0.5:
            bufs[b] += rng.integers(0, 256, int(rng.integers(1, 30))).astype(np.uint8).tobytes()
        which.append(b)
        starts.append(len(bufs[b]))
        bufs[b] += m
    return Packed(
        [bytes(b) for b in bufs],
        np.array(which, np.int64),
        np.array(starts, np.int64),
        np.array([len(m) for m in messages], np.int64),
    )


def stamped(rng: np.random.Generator, n: int) -> list[bytes]:
    """WrenchStamped messages of a few frame_ids (a few lengths), one not CDR_LE."""
    out = []
    for i in range(n):
        frame = ['world', 'a', 'base_link_long_name'][int(rng.integers(0, 3))]
        raw, _ = cdr.encode_stamped(
            np.array([1_700_000_000 * 10**9 + i]), rng.normal(size=(1, 6)), frame, 'wrench'
        )
        out.append(raw)
    out[n // 2] = b'\x01' + out[n // 2][1:]  # big-endian header: left to the deserializer
    return out


def test_packed_is_the_list_of_its_bytes() -> None:
    rng = np.random.default_rng(3)
    messages = [rng.integers(0, 256, int(rng.integers(0, 40))).astype(np.uint8).tobytes()
                for _ in range(300)]  # fmt: skip
    p = packed_of(messages, rng, 4)
    assert (
        len(p) == 300 and list(p) == messages and list(lengths_of(p)) == list(map(len, messages))
    )
    assert [p[i] for i in range(300)] == messages and p[-1] == messages[-1]
    assert list(p[10:250:3]) == messages[10:250:3]
    rows = np.flatnonzero(rng.random(300) < 0.4)
    assert list(p.take(rows)) == [messages[i] for i in rows]
    both = concat([p[:100], p[100:], p[:5]])
    assert list(both) == messages + messages[:5]
    assert len(concat([p[290:], p[295:]]).bufs) == 1  # only the buffers its messages are in


def test_decoding_packed_messages_equals_decoding_their_list() -> None:
    rng = np.random.default_rng(4)
    messages = stamped(rng, 400)
    for nbufs in (1, 3):
        p = packed_of(messages, rng, nbufs)
        for part in (p, p[7:333], p.take(np.flatnonzero(rng.random(400) < 0.5))):
            got, want = cdr.decode_stamped(part, 6), cdr.decode_stamped(list(part), 6)
            for a, b in zip(got[:3], want[:3], strict=True):
                np.testing.assert_array_equal(a, b)
            assert got[3] == want[3]
    back_to_back = Packed(
        [b''.join(messages[:3])], np.zeros(3, np.int64),
        np.cumsum([0, *map(len, messages[:2])]), np.array([len(m) for m in messages[:3]]),
    )  # fmt: skip
    assert list(back_to_back) == messages[:3]
    np.testing.assert_array_equal(
        cdr.decode_stamped(back_to_back, 6)[1], cdr.decode_stamped(messages[:3], 6)[1]
    )
