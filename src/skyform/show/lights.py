"""Reading Skybrush light bytecode back (the writer is :func:`skyform.io.export.keyframe_program`):
SET_COLOR / FADE_TO_COLOR with LEB128 durations in 20 ms ticks, then END."""

from __future__ import annotations

TICKS_PER_SECOND = 50
OP_END, OP_SET_COLOR, OP_FADE_TO_COLOR = 0, 4, 8


def decode(data: bytes) -> list[tuple[str, tuple[int, int, int], float]]:
    """(op, colour, duration [s]) of a SET_COLOR / FADE_TO_COLOR program (for tests, readers)."""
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
