"""The PLY header read and checked against the file's length and the limits before plyfile.

plyfile reads a header line by line with no bound (a comment of megabytes costs seconds) and sizes
its arrays by the element counts the header claims. ``check_ply_header`` finds
``end_header`` within max_header_bytes, and checks every element's count: vertices against
max_points, and every element's rows against the bytes that follow (a fixed-size binary row
needs its size, a list row at least its length field, an ASCII row at least 2 bytes).
"""

from __future__ import annotations

from embank.terrain.io.errors import CorruptFileError, LimitExceededError
from embank.terrain.io.limits import ReadLimits

_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1,
    "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
    "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip
_END = b"end_header"


def check_ply_header(data: bytes, size: int, name: str, limits: ReadLimits) -> int:
    """The vertex count of a PLY of size bytes whose first bytes are data; raises
    CorruptFileError or LimitExceededError for a header the file or the limits cannot hold."""
    if not data.startswith(b"ply"):
        raise CorruptFileError(f"{name} is not a PLY file (it does not start with 'ply')")
    end = data.find(_END, 0, limits.max_header_bytes + len(_END))
    if end < 0:
        if len(data) >= limits.max_header_bytes:
            raise LimitExceededError(
                f"{name} has no end_header in its first {limits.max_header_bytes:,} bytes: a "
                f"PLY header may be at most {limits.max_header_bytes:,} bytes"
            )
        raise CorruptFileError(f"{name} is not a PLY file (its header has no end_header)")
    newline = data.find(b"\n", end)
    body_bytes = size - (newline + 1 if newline >= 0 else size)
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise CorruptFileError(f"{name} has a PLY header that is not ASCII text") from None
    elements = _elements(lines, name)
    binary = any(line.split()[:2] in (["format", "binary_little_endian"],
                                      ["format", "binary_big_endian"]) for line in lines)  # fmt: skip
    vertices = 0
    for element, count, row_bytes in elements:
        if element == "vertex":
            vertices = count
            limits.check_points(name, count)
        least = row_bytes if binary else 2
        if count * least > body_bytes:
            raise CorruptFileError(
                f"{name} is truncated: its header promises {count:,} {element} rows of at "
                f"least {least} bytes, {body_bytes:,} bytes follow the header"
            )
    return vertices


def _elements(lines: list[str], name: str) -> list[tuple[str, int, int]]:
    """(element name, count, least bytes of one binary row) for each element of the header."""
    elements: list[list] = []
    for line in lines:
        words = line.split()
        if not words:
            continue
        if words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise CorruptFileError(f"{name} has a malformed PLY element line {line[:60]!r}")
            elements.append([words[1], int(words[2]), 0])
        elif words[0] == "property" and elements:
            if len(words) >= 5 and words[1] == "list":
                elements[-1][2] += _SIZES.get(words[2], 1)  # the list's length field
            elif len(words) >= 3:
                elements[-1][2] += _SIZES.get(words[1], 1)
    return [(e[0], e[1], max(e[2], 1)) for e in elements]
