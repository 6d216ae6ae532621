"""Map files as other tools write them: PCD ascii / binary / binary_compressed with
intensity and colour (open3d) and organized with NaNs (PCL's layout), PLY as CloudCompare
writes it (either endianness, double xyz, ``scalar_Intensity``) and a PLY mesh, LAS 1.2
formats 0-3 and 1.4 formats 6-8 (laspy, LAZ via lazrs), UTM-size coordinates, E57 with
posed scans, spherical-only scans and invalid points (pye57), XYZ text with headers."""

import uuid

import laspy
import numpy as np
import open3d as o3d
import pytest
from scipy.spatial.transform import Rotation

from i3dslam.errors import DataError
from i3dslam.io.map_readers import check_complete
from i3dslam.io.pointcloud import import_map, iter_point_chunks
from i3dslam.map_io import read_map_pcd


@pytest.fixture
def points():
    return np.random.default_rng(7).uniform(-20, 20, (1000, 3))


def read_all(path):
    return np.concatenate(list(iter_point_chunks(path, chunk_points=300)))


@pytest.mark.parametrize("ascii_, compressed", [(True, False), (False, False), (False, True)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_pcd_with_intensity_and_colour(tmp_path, points, ascii_, compressed, dtype):
    import open3d as o3d

    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(points.astype(dtype)))
    pc.point.intensity = o3d.core.Tensor(np.linspace(0, 1, len(points), dtype=np.float32)[:, None])
    pc.point.colors = o3d.core.Tensor(np.full((len(points), 3), 0.5, np.float32))
    path = tmp_path / "m.pcd"
    assert o3d.t.io.write_point_cloud(str(path), pc, write_ascii=ascii_, compressed=compressed)
    atol = 1e-5 if dtype == np.float32 else 1e-8
    assert np.allclose(read_all(path), points, atol=atol)


def write_pcl_organized(path, points):
    """PCL's binary PCD of a PointXYZRGB + intensity organized cloud (``is_dense`` false:
    NaN where the sensor got no return), rgb packed into a float as PCL does."""
    cloud = np.zeros(len(points), [(n, "<f4") for n in ("x", "y", "z", "rgb", "intensity")])
    for k, n in enumerate("xyz"):
        cloud[n] = points[:, k]
    cloud["rgb"] = np.full(len(points), (200 << 16) | (100 << 8) | 50, "<u4").view("<f4")
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb intensity\n"
        "SIZE 4 4 4 4 4\nTYPE F F F F F\nCOUNT 1 1 1 1 1\nWIDTH 40\nHEIGHT 25\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(points)}\nDATA binary\n"
    )
    path.write_bytes(header.encode() + cloud.tobytes())
    return path


def test_organized_pcd_with_nan_points(tmp_path, points):
    holes = points.copy()
    holes[::10] = np.nan
    path = write_pcl_organized(tmp_path / "org.pcd", holes)
    out = import_map(path, tmp_path / "ds", voxel_m=0.001)
    got = read_map_pcd(out)
    assert len(got) == 900 and np.isfinite(got).all()


def write_cloudcompare_ply(path, points, fmt, dtype):
    order = ">" if fmt == "binary_big_endian" else "<"
    kind = {"f4": "float", "f8": "double"}[dtype]
    names = [("x", dtype), ("y", dtype), ("z", dtype), ("scalar_Intensity", "f4")]
    vertex = np.zeros(len(points), [(n, order + t) for n, t in names] + [("red", "u1")])
    for k, n in enumerate("xyz"):
        vertex[n] = points[:, k]
    header = (
        f"ply\nformat {fmt} 1.0\ncomment Created by CloudCompare v2.13\n"
        f"element vertex {len(points)}\n"
        + "".join(f"property {kind} {n}\n" for n in "xyz")
        + "property float scalar_Intensity\nproperty uchar red\nend_header\n"
    )
    if fmt == "ascii":
        body = "".join(" ".join(repr(v.item()) for v in row) + "\n" for row in vertex).encode()
    else:
        body = vertex.tobytes()
    path.write_bytes(header.encode() + body)
    return path


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("dtype", ["f4", "f8"])
def test_cloudcompare_ply(tmp_path, points, fmt, dtype):
    path = write_cloudcompare_ply(tmp_path / "m.ply", points, fmt, dtype)
    assert np.allclose(read_all(path), points, atol=1e-5 if dtype == "f4" else 1e-9)


def test_ply_mesh_gives_its_vertices_and_says_so(tmp_path, caplog):
    import open3d as o3d

    path = tmp_path / "box.ply"
    mesh = o3d.geometry.TriangleMesh.create_box(2.0, 3.0, 4.0)
    assert o3d.io.write_triangle_mesh(str(path), mesh)
    got = read_all(path)
    assert len(got) == 8 and np.allclose(got.max(axis=0), [2, 3, 4])
    assert "a mesh of 12 faces: only its 8 vertices" in caplog.text


def write_las(path, points, version, point_format, offsets=(0.0, 0.0, 0.0)):
    header = laspy.LasHeader(point_format=point_format, version=version)
    header.scales, header.offsets = [0.001] * 3, list(offsets)
    las = laspy.LasData(header)
    las.x, las.y, las.z = points.T
    las.write(str(path))
    return path


@pytest.mark.parametrize(
    "version, point_format",
    [("1.2", 0), ("1.2", 1), ("1.2", 2), ("1.2", 3)] + [("1.4", 6), ("1.4", 7), ("1.4", 8)],
)
@pytest.mark.parametrize("suffix", [".las", ".laz"])
def test_las_point_formats(tmp_path, points, version, point_format, suffix):
    path = write_las(tmp_path / f"m{suffix}", points, version, point_format)
    assert np.allclose(read_all(path), points, atol=5.1e-4)  # the 1 mm scale


def test_utm_coordinates_keep_millimetres_after_transform(tmp_path, points):
    utm = np.array([500123.0, 5400456.0, 310.0])
    path = write_las(tmp_path / "utm.las", points + utm, "1.4", 6, offsets=[500000, 5400000, 0])
    with pytest.raises(DataError, match=r"utm.las: .*translation -500000 -5400000 0$"):
        import_map(path, tmp_path / "ds", voxel_m=0.001)
    T = np.eye(4)
    T[:3, 3] = [-500000, -5400000, 0]
    np.savetxt(tmp_path / "T.txt", T)
    out = import_map(path, tmp_path / "ds", voxel_m=0.001, transform=tmp_path / "T.txt")
    want = np.round(points + utm, 3) + T[:3, 3]
    got = np.sort(read_map_pcd(out).astype(np.float64), axis=0)
    assert np.abs(got - np.sort(want, axis=0)).max() < 1e-4


def test_far_from_origin_warns_about_float32(tmp_path, points, caplog):
    path = write_las(tmp_path / "far.las", points + [20000.0, 0, 0], "1.2", 0, [20000, 0, 0])
    import_map(path, tmp_path / "ds", voxel_m=0.5)
    assert "float32" in caplog.text and "translation -20000 0 0" in caplog.text


def write_e57_spherical(path, points_scan, q_wxyz, t):
    """One scan of range / azimuth / elevation only (as terrestrial scanners export), posed
    by ``q_wxyz``, ``t``: pye57's low-level libE57 calls (its writer is cartesian only)."""
    import pye57
    from pye57 import libe57

    r = np.linalg.norm(points_scan, axis=1)
    values = {
        "sphericalRange": r,
        "sphericalAzimuth": np.arctan2(points_scan[:, 1], points_scan[:, 0]),
        "sphericalElevation": np.arcsin(points_scan[:, 2] / r),
    }
    e57 = pye57.E57(str(path), mode="w")
    f = e57.image_file
    scan, pose, rot, trans, proto = (libe57.StructureNode(f) for _ in range(5))
    scan.set("guid", libe57.StringNode(f, f"{{{uuid.uuid4()}}}"))
    scan.set("pose", pose)
    pose.set("rotation", rot)
    pose.set("translation", trans)
    for k, v in zip("wxyz", q_wxyz):
        rot.set(k, libe57.FloatNode(f, float(v)))
    for k, v in zip("xyz", t):
        trans.set(k, libe57.FloatNode(f, float(v)))
    for name, v in values.items():
        lo, hi = float(v.min()), float(v.max())
        proto.set(name, libe57.FloatNode(f, lo, libe57.E57_DOUBLE, lo, hi))
    node = libe57.CompressedVectorNode(f, proto, libe57.VectorNode(f, True))
    scan.set("points", node)
    e57.data3d.append(scan)
    arrays, buffers = e57.make_buffers(list(values), len(r))
    for name, v in values.items():
        arrays[name][:] = v
    writer = node.writer(buffers)
    writer.write(len(r))
    writer.close()
    del e57
    return path


def test_e57_posed_scans_spherical_and_invalid_points(tmp_path, points):
    import pye57

    R = Rotation.from_euler("z", 30, degrees=True)
    q_wxyz = np.roll(R.as_quat(), 1)
    path = tmp_path / "two.e57"
    e57 = pye57.E57(str(path), mode="w")
    invalid = (np.arange(len(points)) % 10 == 0).astype(np.int8)
    xyz = {f"cartesian{a}": points[:, k] for k, a in enumerate("XYZ")}
    e57.write_scan_raw(xyz, rotation=np.array([1.0, 0, 0, 0]), translation=np.zeros(3))
    e57.write_scan_raw(
        {**xyz, "cartesianInvalidState": invalid}, rotation=q_wxyz, translation=np.array([50, 0, 1])
    )
    del e57
    got = read_all(path)
    moved = R.apply(points[invalid == 0]) + [50, 0, 1]
    assert len(got) == 1900 and np.allclose(got, np.r_[points, moved], atol=1e-4)
    sph = write_e57_spherical(tmp_path / "sph.e57", points, q_wxyz, [5, 6, 7])
    assert np.allclose(read_all(sph), R.apply(points) + [5, 6, 7], atol=1e-9)


@pytest.mark.parametrize(
    "header, sep, extra",
    [("X,Y,Z\n", ",", 0), ("//X Y Z R G B\n", " ", 3), ("", ";", 1), ("x\ty\tz\n", "\t", 2)],
)
def test_text_clouds(tmp_path, points, header, sep, extra):
    path = tmp_path / "m.xyz"
    with open(path, "w") as f:
        f.write(header)
        np.savetxt(f, np.c_[points, np.ones((len(points), extra))], fmt="%.6f", delimiter=sep)
    assert np.allclose(read_all(path), points, atol=1e-6)


def test_semicolon_csv_with_decimal_commas(tmp_path, points):
    path = tmp_path / "m.csv"
    lines = [";".join(f"{v:.4f}".replace(".", ",") for v in p) + ";7" for p in points]
    path.write_text("X;Y;Z;Klasse\n" + "\n".join(lines) + "\n")
    assert np.allclose(read_all(path), points, atol=1e-4)


def test_text_cloud_errors_name_the_lines(tmp_path, points):
    path = tmp_path / "m.txt"
    lines = [" ".join(f"{v:.3f}" for v in p) for p in points[:400]]
    lines[350] = "1.0 oops 2.0"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"m.txt: lines 301-400: not x y z numbers"):
        read_all(path)
    path.write_text("name,comment\nfoo,bar\n")
    with pytest.raises(DataError, match=r"m.txt: no line of x y z numbers"):
        read_all(path)


def _pcd(path, points, **kw):
    import open3d as o3d

    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(points.astype(np.float32)))
    assert o3d.t.io.write_point_cloud(str(path), pc, **kw)
    return path


CUT_WRITERS = {
    "ascii.pcd": lambda p, x: _pcd(p, x, write_ascii=True),
    "binary.pcd": lambda p, x: _pcd(p, x),
    "compressed.pcd": lambda p, x: _pcd(p, x, compressed=True),
    "ascii.ply": lambda p, x: write_cloudcompare_ply(p, x, "ascii", "f4"),
    "binary.ply": lambda p, x: write_cloudcompare_ply(p, x, "binary_little_endian", "f8"),
    "m.las": lambda p, x: write_las(p, x, "1.2", 3),
    "m.laz": lambda p, x: write_las(p, x, "1.4", 6),
}


@pytest.mark.parametrize("name", sorted(CUT_WRITERS))
def test_cut_files_are_one_clear_error(tmp_path, points, name):
    """open3d fills a cut PCD / PLY's missing points with zeros or garbage: the header's
    point count is checked against the file's size."""
    path = CUT_WRITERS[name](tmp_path / name, points)
    path.write_bytes(path.read_bytes()[: int(0.6 * path.stat().st_size)])
    with pytest.raises(
        DataError, match=rf"{name}: (truncated: the header declares 1000|not a rea)"
    ):
        import_map(path, tmp_path / "ds")


def test_cut_e57_and_empty_or_foreign_files(tmp_path, points):
    import pye57

    e57 = pye57.E57(str(tmp_path / "m.e57"), mode="w")
    e57.write_scan_raw({f"cartesian{a}": points[:, k] for k, a in enumerate("XYZ")})
    del e57
    data = (tmp_path / "m.e57").read_bytes()
    (tmp_path / "m.e57").write_bytes(data[: len(data) // 2])
    with pytest.raises(
        DataError, match=r"m.e57: not a readable E57 file .*\(size in file [^;]*\)$"
    ):
        import_map(tmp_path / "m.e57", tmp_path / "ds")
    (tmp_path / "e.pcd").write_bytes(b"")
    with pytest.raises(DataError, match=r"e.pcd: empty file"):
        import_map(tmp_path / "e.pcd", tmp_path / "ds")
    (tmp_path / "x.ply").write_bytes(b"solid cube\n")
    with pytest.raises(DataError, match=r"x.ply: not a PLY file"):
        import_map(tmp_path / "x.ply", tmp_path / "ds")


def test_text_clouds_stream_in_bounded_chunks(tmp_path):
    xyz = np.random.default_rng(0).uniform(-50, 50, (2500, 3))
    path = tmp_path / "cloud.csv"
    path.write_text("x,y,z\n" + "".join(f"{a:.4f},{b:.4f},{c:.4f}\n" for a, b, c in xyz))
    chunks = list(iter_point_chunks(path, chunk_points=1000))
    assert all(len(c) <= 1000 for c in chunks) and len(chunks) >= 3
    np.testing.assert_allclose(np.concatenate(chunks), xyz, atol=1e-4)


def test_check_complete_finds_a_cut_binary_pcd(tmp_path):
    cloud = o3d.geometry.PointCloud(
        o3d.utility.Vector3dVector(np.random.default_rng(1).uniform(0, 5, (400, 3)))
    )
    whole = tmp_path / "whole.pcd"
    o3d.io.write_point_cloud(str(whole), cloud, write_ascii=False)
    check_complete(whole)  # complete: no error
    cut = tmp_path / "cut.pcd"
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match="cut.pcd"):
        check_complete(cut)
