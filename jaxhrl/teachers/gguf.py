"""A GGUF file's header read far enough to say whether llama.cpp can load it: the magic and
version, every metadata entry, every tensor's shape, type and offset, and that the file is long
enough to hold the tensors. llama.cpp itself, given a file that is no GGUF or is cut short,
fails only after seconds with a traceback; the programs check first and say it in one line."""

from __future__ import annotations

import os
import struct

# Scalar metadata value types (GGUF's numbering) -> struct format; 8: string, 9: array.
_SCALARS = {0: "B", 1: "b", 2: "H", 3: "h", 4: "I", 5: "i", 6: "f", 7: "?", 10: "Q", 11: "q", 12: "d"}
# ggml tensor types -> (elements a block, bytes a block); a type not listed is only bounds-checked.
_BLOCKS = {0: (1, 4), 1: (1, 2), 2: (32, 18), 3: (32, 20), 6: (32, 22), 7: (32, 24), 8: (32, 34),
           9: (32, 36), 10: (256, 84), 11: (256, 110), 12: (256, 144), 13: (256, 176), 14: (256, 210),
           15: (256, 292), 24: (1, 1), 25: (1, 2), 26: (1, 4), 27: (1, 8), 28: (1, 8), 30: (1, 2)}


class NotGGUF(ValueError):
    """The file is not a GGUF model llama.cpp could load (one line for the user)."""


class _Reader:
    def __init__(self, f, size: int):
        self.f, self.size = f, size

    def read(self, n: int) -> bytes:
        if n > self.size - self.f.tell():
            raise NotGGUF(f"cut short: it ends at byte {self.size} inside its header")
        return self.f.read(n)

    def unpack(self, fmt: str):
        return struct.unpack("<" + fmt, self.read(struct.calcsize(fmt)))[0]

    def string(self) -> bytes:
        return self.read(self.unpack("Q"))

    def value(self, kind: int):
        if kind in _SCALARS:
            return self.unpack(_SCALARS[kind])
        if kind == 8:
            return self.string()
        if kind == 9:
            item, count = self.unpack("I"), self.unpack("Q")
            if item in _SCALARS:  # skipped in one read: a vocabulary holds tens of thousands
                self.read(count * struct.calcsize(_SCALARS[item]))
                return None
            for _ in range(count):
                self.value(item)
            return None
        raise NotGGUF(f"unknown metadata type {kind}")


def check(path) -> None:
    """Raise `NotGGUF` unless ``path`` holds a whole GGUF (version 2 or 3) model."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        r = _Reader(f, size)
        if size < 24 or r.read(4) != b"GGUF":
            raise NotGGUF("not a GGUF model file (no GGUF header)")
        version = r.unpack("I")
        if version not in (2, 3):
            raise NotGGUF(f"GGUF version {version}, not 2 or 3")
        tensors, entries = r.unpack("Q"), r.unpack("Q")
        alignment = 32
        for _ in range(entries):
            key, kind = r.string(), r.unpack("I")
            value = r.value(kind)
            if key == b"general.alignment" and isinstance(value, int) and value > 0:
                alignment = value
        end = 0
        for _ in range(tensors):
            r.string()
            dims = [r.unpack("Q") for _ in range(r.unpack("I"))]
            kind, offset = r.unpack("I"), r.unpack("Q")
            elements = 1
            for d in dims:
                elements *= d
            block, nbytes = _BLOCKS.get(kind, (1, 0))
            end = max(end, offset + -(-elements // block) * nbytes)
        data = -(-f.tell() // alignment) * alignment
    if data + end > size:
        raise NotGGUF(f"cut short: {size} bytes, its tensors need {data + end}")
