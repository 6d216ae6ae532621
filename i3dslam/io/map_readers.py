"""Point-cloud map files as float64 chunks ``[n, 3]`` in the file's frame, one reader per
format: laspy (LAS/LAZ), pye57 (E57), open3d (PCD, PLY) and numpy (XYZ-like text).

What other tools write and how it is read (the table in ``docs/recordings.md``):

* LAS 1.2 formats 0-3, 1.4 formats 6-8, LAZ: the stored integers times scale plus offset,
  in float64 (UTM-size coordinates keep their millimetres until ``--transform``).
* E57: every scan moved by its own header pose; cartesian or spherical-only scans; points
  flagged invalid are left out (pye57's ``read_scan``).
* PCD ascii / binary / binary_compressed, PLY ascii / binary either endianness, float or
  double: positions only; NaN points of organized clouds are dropped later. A PLY mesh
  gives its vertices (logged: its faces are not sampled).
* Text (``.xyz``, ``.txt``, ``.csv``, ``.asc``): x y z first, then any columns; space, tab,
  comma or semicolon separated (semicolons with decimal commas too); header lines
  (``X,Y,Z``, ``//X Y Z``) before the numbers.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator
from itertools import chain, islice, takewhile
from pathlib import Path

import numpy as np

from ..errors import DataError

log = logging.getLogger(__name__)

TEXT_SUFFIXES = (".xyz", ".txt", ".csv", ".asc")
MAP_SUFFIXES = (".pcd", ".ply", ".las", ".laz", ".e57", *TEXT_SUFFIXES)
DEFAULT_CHUNK_POINTS = 5_000_000
TEXT_CHUNK_LINES = 1_000_000  # a line is a Python str (~80 B) until numpy parses the chunk
_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def iter_point_chunks(path: Path, chunk_points: int = DEFAULT_CHUNK_POINTS) -> Iterator[np.ndarray]:
    """Points of a map file as float64 chunks ``[n, 3]`` (file frame)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: map file not found")
    suffix = path.suffix.lower()
    if suffix not in MAP_SUFFIXES:
        raise DataError(f"{path}: unknown map format (supported: {', '.join(MAP_SUFFIXES)})")
    if not path.stat().st_size:
        raise DataError(f"{path}: empty file")
    if suffix in (".las", ".laz"):
        yield from _las_chunks(path, chunk_points)
    elif suffix == ".e57":
        yield from _e57_chunks(path)
    elif suffix in TEXT_SUFFIXES:
        yield from _text_chunks(path, min(chunk_points, TEXT_CHUNK_LINES))
    else:
        yield from _open3d_chunks(path, chunk_points)


def _las_chunks(path: Path, chunk_points: int) -> Iterator[np.ndarray]:
    import laspy

    errors: tuple[type[Exception], ...] = (laspy.LaspyException, OSError, ValueError)
    try:
        import lazrs

        errors += (lazrs.LazrsError,)  # a cut LAZ file fails inside the decompressor
    except ImportError:
        pass
    laspy_log = logging.getLogger("laspy")  # it logs a cut LAZ file's error before raising it
    level = laspy_log.level
    laspy_log.setLevel(logging.CRITICAL)
    try:
        with laspy.open(path) as reader:
            header = reader.header
            if header.point_count == 0:
                raise DataError(f"{path}: LAS file has no points")
            if not header.are_points_compressed:
                have = (
                    path.stat().st_size - header.offset_to_point_data
                ) // header.point_format.size
                _complete_or_fail(
                    path,
                    have >= header.point_count,
                    header.point_count,
                    "points",
                    have,
                    header.point_count,
                )
            scales, offsets = reader.header.scales, reader.header.offsets
            for chunk in reader.chunk_iterator(chunk_points):
                xyz = np.empty((len(chunk), 3))  # scaled from the stored integers
                for k, name in enumerate("XYZ"):
                    np.multiply(chunk[name], scales[k], out=xyz[:, k])
                    xyz[:, k] += offsets[k]
                yield xyz
    except errors as exc:
        raise DataError(f"{path}: not a readable LAS/LAZ file ({exc})") from None
    finally:
        laspy_log.setLevel(level)


def _e57_chunks(path: Path) -> Iterator[np.ndarray]:
    import pye57
    from pye57.libe57 import E57Exception

    try:
        e57 = pye57.E57(str(path))
        for scan in range(e57.scan_count):
            data = e57.read_scan(scan, ignore_missing_fields=True, transform=True)
            yield np.stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]], axis=1)
    except (E57Exception, RuntimeError, KeyError, ValueError) as exc:
        reason = str(exc).splitlines()[0]  # libE57 appends its debug context
        raise DataError(f"{path}: not a readable E57 file with 3D points ({reason})") from None


def _open3d_chunks(path: Path, chunk_points: int) -> Iterator[np.ndarray]:
    import open3d as o3d

    check_complete(path)  # open3d fills a cut file's missing points with zeros or garbage
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        cloud = o3d.t.io.read_point_cloud(str(path))
    if "positions" not in cloud.point or not len(cloud.point.positions):
        raise DataError(f"{path}: no points (empty, malformed or truncated file)")
    if path.suffix.lower() == ".ply":
        _note_mesh(path, len(cloud.point.positions))
    points = cloud.point.positions.numpy()
    for start in range(0, len(points), chunk_points):
        yield points[start : start + chunk_points].astype(np.float64)


def _note_mesh(path: Path, n_vertices: int) -> None:
    """A PLY with faces is a mesh: its vertices are read as points (logged)."""
    with path.open("rb") as f:
        header = f.read(4096).split(b"end_header")[0].decode("ascii", "replace")
    faces = re.search(r"^element\s+face\s+(\d+)", header, re.MULTILINE)
    if faces and int(faces.group(1)):
        log.warning(
            "%s: a mesh of %s faces: only its %d vertices are read as points (sample the "
            "surface into a point cloud first for a denser map)",
            path,
            faces.group(1),
            n_vertices,
        )


def _text_chunks(path: Path, chunk_points: int) -> Iterator[np.ndarray]:
    """x y z of the first three columns of a text cloud, ``chunk_points`` lines at a time."""
    try:
        with path.open(encoding="utf-8-sig") as f:
            line_no, first = _first_numeric_line(path, f)
            delimiter = next((d for d in (";", ",") if d in first), None)
            lines = chain([first], f)  # the file object streams: never all lines at once
            if delimiter == ";" and "," in first:  # semicolon CSV with decimal commas
                lines = (line.replace(",", ".") for line in lines)
            while chunk := list(islice(lines, chunk_points)):
                try:
                    yield np.loadtxt(chunk, delimiter=delimiter, usecols=(0, 1, 2), ndmin=2)
                except ValueError as exc:
                    raise DataError(
                        f"{path}: lines {line_no}-{line_no + len(chunk) - 1}: not x y z "
                        f"numbers ({exc})"
                    ) from None
                line_no += len(chunk)
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a text point cloud") from None


def _first_numeric_line(path: Path, f) -> tuple[int, str]:
    """Skip header lines (column names, ``//`` comments) -> the first line of numbers."""
    for line_no, line in enumerate(f, start=1):
        fields = re.split(r"[\s,;]+", line.strip())
        if len(fields) >= 3 and all(_NUMBER.match(x) for x in fields[:3]):
            return line_no, line
        if line_no > 100:
            break
    raise DataError(f"{path}: no line of x y z numbers in the first 100 lines")


# --------------------------------------------------------------------------- truncation

_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2,
              "int16": 2, "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4,
              "float": 4, "float32": 4, "double": 8, "float64": 8}  # fmt: skip


def check_complete(path: Path) -> None:
    """A PCD or PLY file holding fewer points than its header declares -> ``DataError``
    (a header this cannot parse is left to open3d, which reports it)."""
    with path.open("rb") as f:
        head = f.read(65536)
    if path.suffix.lower() == ".ply" and not head.startswith(b"ply"):
        raise DataError(f"{path}: not a PLY file (it does not start with 'ply')")
    try:
        if path.suffix.lower() == ".pcd":
            _check_pcd(path, head)
        elif head.startswith(b"ply"):
            _check_ply(path, head)
    except (ValueError, IndexError):
        return


def _check_pcd(path: Path, head: bytes) -> None:
    data = head.find(b"\nDATA ")
    if data < 0:
        return
    end = head.index(b"\n", data + 1) + 1
    keys = _header_keys(head[:end], b"#")
    n = int(keys["POINTS"][0])
    step = sum(int(a) * int(b) for a, b in zip(keys["SIZE"], keys["COUNT"]))
    kind = keys["DATA"][0]
    if kind == "binary_compressed":  # uint32 compressed size, uint32 raw size, then the data
        want = int.from_bytes(head[end : end + 4], "little")
        have = path.stat().st_size - end - 8
        _complete_or_fail(path, have >= want, n, "compressed bytes", have, want)
    elif kind == "binary":
        have = (path.stat().st_size - end) // step
        _complete_or_fail(path, have >= n, n, "points", have, n)
    else:
        have = _count_lines(path, end)
        _complete_or_fail(path, have >= n, n, "lines", have, n)


def _check_ply(path: Path, head: bytes) -> None:
    end = head.index(b"\n", head.index(b"end_header")) + 1
    lines = head[:end].decode("ascii", "replace").splitlines()
    fmt = next(ln.split()[1] for ln in lines if ln.startswith("format"))
    words = [ln.split() for ln in lines if ln.startswith(("element", "property"))]
    if words[0][:2] != ["element", "vertex"]:
        return  # vertices not first: their offset is unknown
    n = int(words[0][2])
    props = list(takewhile(lambda w: w[0] == "property", words[1:]))
    if fmt == "ascii":
        have = _count_lines(path, end)
        _complete_or_fail(path, have >= n, n, "lines", have, n)
    elif all(len(w) == 3 and w[1] in _PLY_SIZES for w in props):  # no list properties
        have = (path.stat().st_size - end) // sum(_PLY_SIZES[w[1]] for w in props)
        _complete_or_fail(path, have >= n, n, "vertices", have, n)


def _header_keys(header: bytes, comment: bytes) -> dict[str, list[str]]:
    keys = {}
    for line in header.splitlines():
        if line and not line.startswith(comment):
            name, *values = line.decode("ascii", "replace").split()
            keys[name] = values
    return keys


def _count_lines(path: Path, start: int) -> int:
    """Non-empty lines from byte ``start`` on, read in 16 MB blocks."""
    n, last = 0, b"\n"
    with path.open("rb") as f:
        f.seek(start)
        while block := f.read(1 << 24):
            n += block.count(b"\n") - block.count(b"\n\n")
            last = block[-1:]
    return n + (last != b"\n")


def _complete_or_fail(path: Path, ok: bool, n: int, unit: str, have: int, want: int) -> None:
    if not ok:
        raise DataError(
            f"{path}: truncated: the header declares {n} points, the file holds {have} of "
            f"{want} {unit}"
        )
