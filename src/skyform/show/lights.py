"""Light programs of a show: keyframes -> Skybrush light bytecode.

# merge: flight's export writes TimedShow.lights as SET_COLOR / FADE_TO_COLOR programs; this is
# the stand-in it replaces.

A drone's program: SET_COLOR to its first colour, then for every later keyframe FADE_TO_COLOR
over the time since the previous one (SET_COLOR, a hold, where the colour does not change), then
END. Times are whole 20 ms ticks, rounded once from the keyframe's time (so no drift builds up).
"""

from __future__ import annotations

import numpy as np

TICKS_PER_SECOND = 50
OP_END, OP_SET_COLOR, OP_FADE_TO_COLOR = 0, 4, 8


def _leb128(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def program(times: np.ndarray, colors: np.ndarray) -> bytes:
    """Bytecode for one drone: keyframe times (K,) [s] and colours (K, 3) uint8."""
    ticks = np.round(np.asarray(times, dtype=np.float64) * TICKS_PER_SECOND).astype(np.int64)
    c = np.asarray(colors, dtype=np.uint8)
    out = bytearray([OP_SET_COLOR, *c[0].tolist()]) + _leb128(0)
    for j in range(1, ticks.size):
        d = int(max(0, ticks[j] - ticks[j - 1]))
        same = bool((c[j] == c[j - 1]).all())
        out += bytes([OP_SET_COLOR if same or d == 0 else OP_FADE_TO_COLOR, *c[j].tolist()])
        out += _leb128(d)
    out.append(OP_END)
    return bytes(out)


def decode(data: bytes) -> list[tuple[str, tuple[int, int, int], float]]:
    """(op, colour, duration [s]) of a program written by :func:`program` (for tests/readers)."""
    names = {OP_SET_COLOR: "set", OP_FADE_TO_COLOR: "fade"}
    out, k = [], 0
    while k < len(data):
        op = data[k]
        if op == OP_END:
            break
        if op not in names:
            raise ValueError(f"opcode {op} at byte {k}")
        rgb = (data[k + 1], data[k + 2], data[k + 3])
        k += 4
        v, shift = 0, 0
        while True:
            b = data[k]
            k += 1
            v |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                break
        out.append((names[op], rgb, v / TICKS_PER_SECOND))
    return out
