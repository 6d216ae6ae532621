"""Triangle meshes of simulated worlds, with one material and object id per triangle.

``MeshBuilder`` assembles worlds from low-poly primitives (boxes, prisms, cylinders,
ellipsoids, height fields); ``TriangleMesh`` is the immutable result that the renderer and
the LiDAR simulator ray-cast against (``to_open3d``). Object ids let the renderer vary
texture offset and tint per object so that repeated primitives do not look identical.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .materials import Material


@dataclass(frozen=True)
class TriangleMesh:
    """``vertices`` ``[V, 3]`` float32 (world, m); ``triangles`` ``[T, 3]`` int32;
    ``material_ids`` ``[T]`` int16 (``Material``); ``object_ids`` ``[T]`` int32."""

    vertices: np.ndarray
    triangles: np.ndarray
    material_ids: np.ndarray
    object_ids: np.ndarray

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    @staticmethod
    def concatenate(meshes: list[TriangleMesh]) -> TriangleMesh:
        """One mesh from several (object ids are kept as they are)."""
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        return TriangleMesh(
            vertices=np.concatenate([m.vertices for m in meshes]).astype(np.float32),
            triangles=np.concatenate([m.triangles + o for m, o in zip(meshes, offsets)]).astype(
                np.int32
            ),
            material_ids=np.concatenate([m.material_ids for m in meshes]).astype(np.int16),
            object_ids=np.concatenate([m.object_ids for m in meshes]).astype(np.int32),
        )

    def to_open3d(self):
        """As an ``open3d.t.geometry.TriangleMesh`` (for ``RaycastingScene.add_triangles``)."""
        import open3d as o3d

        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(self.vertices.astype(np.float32))
        mesh.triangle.indices = o3d.core.Tensor(self.triangles.astype(np.int32))
        return mesh


def _rot_z(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# Unit cube [-0.5, 0.5]^3, 12 outward-facing triangles (counter-clockwise seen from outside).
_CUBE_VERTS = np.array(
    [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], dtype=np.float64
)
_CUBE_TRIS = np.array(
    [
        [0, 1, 3],
        [0, 3, 2],  # -x
        [4, 6, 7],
        [4, 7, 5],  # +x
        [0, 4, 5],
        [0, 5, 1],  # -y
        [2, 3, 7],
        [2, 7, 6],  # +y
        [0, 2, 6],
        [0, 6, 4],  # -z
        [1, 5, 7],
        [1, 7, 3],  # +z
    ],
    dtype=np.int64,
)


class MeshBuilder:
    """Accumulates primitives; ``build()`` returns one ``TriangleMesh``.

    Every ``add_*`` returns the object id it used (a fresh one unless ``object_id`` is given).
    """

    def __init__(self, first_object_id: int = 0) -> None:
        self._verts: list[np.ndarray] = []
        self._tris: list[np.ndarray] = []
        self._mats: list[np.ndarray] = []
        self._objs: list[np.ndarray] = []
        self._n_verts = 0
        self._next_object_id = first_object_id

    def new_object_id(self) -> int:
        self._next_object_id += 1
        return self._next_object_id - 1

    def add_triangles(
        self,
        vertices: np.ndarray,
        triangles: np.ndarray,
        material: Material | np.ndarray,
        object_id: int | None = None,
    ) -> int:
        """Raw triangles; ``material`` is one ``Material`` or one per triangle."""
        oid = self.new_object_id() if object_id is None else object_id
        tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        self._verts.append(np.asarray(vertices, dtype=np.float64).reshape(-1, 3))
        self._tris.append(tris + self._n_verts)
        self._mats.append(np.broadcast_to(np.asarray(material, dtype=np.int16), (len(tris),)))
        self._objs.append(np.full(len(tris), oid, dtype=np.int32))
        self._n_verts += len(self._verts[-1])
        return oid

    def add_box(
        self,
        center: np.ndarray,
        size: np.ndarray,
        material: Material,
        yaw_rad: float = 0.0,
        object_id: int | None = None,
    ) -> int:
        """Box of ``size`` = (length along yaw, width, height), centred at ``center``."""
        verts = (_CUBE_VERTS * np.asarray(size, dtype=np.float64)) @ _rot_z(yaw_rad).T
        return self.add_triangles(verts + np.asarray(center), _CUBE_TRIS, material, object_id)

    def add_cylinder(
        self,
        base_center: np.ndarray,
        radius: float,
        height: float,
        material: Material,
        segments: int = 8,
        top_radius: float | None = None,
        object_id: int | None = None,
    ) -> int:
        """Vertical (truncated) cone/cylinder standing on ``base_center``, with caps."""
        top_radius = radius if top_radius is None else top_radius
        ang = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
        ring = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
        bottom = ring * radius
        top = ring * top_radius + np.array([0.0, 0.0, height])
        verts = np.concatenate([bottom, top, [[0, 0, 0], [0, 0, height]]]) + np.asarray(base_center)
        i = np.arange(segments)
        j = (i + 1) % segments
        sides = np.concatenate(
            [np.stack([i, j, j + segments], 1), np.stack([i, j + segments, i + segments], 1)]
        )
        caps = np.concatenate(
            [
                np.stack([np.full(segments, 2 * segments), j, i], 1),
                np.stack([np.full(segments, 2 * segments + 1), i + segments, j + segments], 1),
            ]
        )
        return self.add_triangles(verts, np.concatenate([sides, caps]), material, object_id)

    def add_ellipsoid(
        self,
        center: np.ndarray,
        radii: np.ndarray,
        material: Material,
        rings: int = 5,
        segments: int = 8,
        object_id: int | None = None,
    ) -> int:
        """Low-poly UV ellipsoid (tree crowns, bushes, heads)."""
        lat = np.linspace(-np.pi / 2, np.pi / 2, rings + 1)[1:-1]
        lon = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
        la, lo = np.meshgrid(lat, lon, indexing="ij")
        body = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], -1)
        verts = np.concatenate([body.reshape(-1, 3), [[0, 0, -1], [0, 0, 1]]])
        verts = verts * np.asarray(radii) + np.asarray(center)
        tris = []
        n_lat = len(lat)
        for r in range(n_lat - 1):
            a = r * segments + np.arange(segments)
            b = r * segments + (np.arange(segments) + 1) % segments
            tris += [
                np.stack([a, b, b + segments], 1),
                np.stack([a, b + segments, a + segments], 1),
            ]
        s, n = n_lat * segments, n_lat * segments + 1
        first = np.arange(segments)
        last = (n_lat - 1) * segments + np.arange(segments)
        tris.append(np.stack([np.full(segments, s), (first + 1) % segments, first], 1))
        tris.append(
            np.stack(
                [np.full(segments, n), last, (n_lat - 1) * segments + (first + 1) % segments], 1
            )
        )
        return self.add_triangles(verts, np.concatenate(tris), material, object_id)

    def add_quad(
        self, corners: np.ndarray, material: Material, object_id: int | None = None
    ) -> int:
        """Planar quad from 4 corners in order (both sides are hit by rays)."""
        return self.add_triangles(np.asarray(corners), [[0, 1, 2], [0, 2, 3]], material, object_id)

    def add_heightfield(
        self,
        xs: np.ndarray,
        ys: np.ndarray,
        z: np.ndarray,
        material: Material | np.ndarray,
        object_id: int | None = None,
    ) -> int:
        """Terrain over the grid ``xs`` ``[nx]`` x ``ys`` ``[ny]`` with heights ``z`` ``[ny, nx]``.

        ``material`` is one ``Material`` or one per grid cell ``[ny-1, nx-1]`` (both triangles
        of a cell share it).
        """
        xx, yy = np.meshgrid(xs, ys)
        verts = np.stack([xx, yy, z], axis=-1).reshape(-1, 3)
        ny, nx = z.shape
        idx = np.arange(ny * nx).reshape(ny, nx)
        a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
        c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
        tris = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
        mat = np.asarray(material, dtype=np.int16)
        if mat.ndim:
            mat = np.concatenate([mat.ravel(), mat.ravel()])
        return self.add_triangles(verts, tris, mat, object_id)

    def build(self) -> TriangleMesh:
        if not self._tris:
            return TriangleMesh(
                np.zeros((0, 3), np.float32),
                np.zeros((0, 3), np.int32),
                np.zeros(0, np.int16),
                np.zeros(0, np.int32),
            )
        return TriangleMesh(
            vertices=np.concatenate(self._verts).astype(np.float32),
            triangles=np.concatenate(self._tris).astype(np.int32),
            material_ids=np.concatenate(self._mats).astype(np.int16),
            object_ids=np.concatenate(self._objs).astype(np.int32),
        )
