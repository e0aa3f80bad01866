"""PCD (Point Cloud Data, PCL's format) bytes -> numpy, as a Viam camera's ``get_point_cloud`` returns it.

Header lines (``#`` comments allowed): VERSION, FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT,
VIEWPOINT, POINTS, DATA. ``DATA ascii`` and ``DATA binary`` are read (any fields, any
COUNT; little-endian, as PCL and the RDK write); ``binary_compressed`` (LZF) is refused
with a message. The RDK writes ``FIELDS x y z`` or ``x y z rgb``, float32, in **metres**
(its internal millimetres / 1000). VIEWPOINT is not applied (PCL does not either).
"""

from __future__ import annotations

import numpy as np

_TYPE_CHARS = {"F": "f", "I": "i", "U": "u"}


class PCDError(ValueError):
    """The bytes are not a PCD this reader understands; the message says what is wrong."""


def parse_header(data: bytes) -> tuple[dict[str, list[str]], int]:
    """(header keyword -> tokens, byte offset of the first data byte)."""
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            raise PCDError("PCD header has no DATA line")
        line = data[pos:end].decode("ascii", errors="replace").split("#", 1)[0].strip()
        pos = end + 1
        if not line:
            continue
        key, *tokens = line.split()
        header[key.upper()] = tokens
        if key.upper() == "DATA":
            return header, pos


def _field_layout(header: dict[str, list[str]]) -> tuple[list[str], np.dtype, list[int]]:
    try:
        fields = header["FIELDS"]
    except KeyError:
        raise PCDError("PCD header has no FIELDS line") from None
    n = len(fields)
    sizes = [int(v) for v in header.get("SIZE", ["4"] * n)]
    types = header.get("TYPE", ["F"] * n)
    counts = [int(v) for v in header.get("COUNT", ["1"] * n)]
    if not (len(sizes) == len(types) == len(counts) == n):
        raise PCDError(f"PCD header: FIELDS has {n} entries but SIZE/TYPE/COUNT have "
                       f"{len(sizes)}/{len(types)}/{len(counts)}")
    names, formats = [], []
    for i, (f, s, t, c) in enumerate(zip(fields, sizes, types, counts)):
        if t.upper() not in _TYPE_CHARS or s not in (1, 2, 4, 8):
            raise PCDError(f"PCD field {f!r}: unsupported TYPE {t} SIZE {s}")
        fmt = f"<{_TYPE_CHARS[t.upper()]}{s}"
        names.append(f if f not in names else f"{f}_{i}")  # PCL pads with repeated "_"
        formats.append((fmt, (c,)) if c > 1 else fmt)
    dtype = np.dtype({"names": names, "formats": formats})
    for axis in ("x", "y", "z"):
        if axis not in names:
            raise PCDError(f"PCD has no {axis!r} field (FIELDS {' '.join(fields)})")
    return names, dtype, counts


def parse_pcd(data: bytes) -> np.ndarray:
    """(N, 3) float64 x, y, z of every finite point, in the PCD's own units and frame.

    Raises PCDError on a malformed or unsupported PCD (truncated data, missing x/y/z, POINTS
    not matching WIDTH x HEIGHT, binary_compressed).
    """
    header, offset = parse_header(data)
    names, dtype, counts = _field_layout(header)
    ncols = sum(counts)
    width = int(header.get("WIDTH", ["0"])[0])
    height = int(header.get("HEIGHT", ["1"])[0])
    points = int(header.get("POINTS", [str(width * height)])[0])
    if "WIDTH" in header and width * height != points:
        raise PCDError(f"PCD POINTS {points} does not match WIDTH x HEIGHT = {width} x {height}")
    kind = header["DATA"][0].lower() if header["DATA"] else ""
    if kind == "binary":
        need = points * dtype.itemsize
        if len(data) - offset < need:
            raise PCDError(f"PCD binary data truncated: {len(data) - offset} bytes for {points} points "
                           f"of {dtype.itemsize} bytes")
        rec = np.frombuffer(data, dtype=dtype, count=points, offset=offset)
        xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
    elif kind == "ascii":
        tokens = data[offset:].split()
        if len(tokens) < points * ncols:
            raise PCDError(f"PCD ascii data has {len(tokens)} values for {points} points x {ncols} columns")
        try:
            table = np.array(tokens[: points * ncols], dtype=np.float64).reshape(points, ncols)
        except ValueError as e:
            raise PCDError(f"PCD ascii data is not numeric: {e}") from None
        col = dict(zip(names, np.cumsum([0, *counts])[:-1]))
        xyz = table[:, [col["x"], col["y"], col["z"]]]
    elif kind == "binary_compressed":
        raise PCDError("PCD DATA binary_compressed (LZF) is not supported; have the camera send "
                       "DATA binary (the RDK's GetPointCloud does)")
    else:
        raise PCDError(f"PCD DATA {kind!r} is not one of ascii, binary")
    return xyz[np.all(np.isfinite(xyz), axis=1)]
