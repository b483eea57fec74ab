"""Procedural closed triangle meshes with thin and thick parts, for the study scenes (Sec. 4.2).

The paper's shapes (Lucy, Dragon, Buddha from the Stanford repository, and a
star-shaped Candle) mix thick parts, whose appearance is dominated by
multiple scattering, with thin ones where low-order scattering shows the
phase function. The Stanford models are not bundled, so the study uses
these procedural stand-ins (all in millimetres, +z up, resting on z = 0,
centred on the z axis):

* ``candle``: the star-shaped candle of Fig. 4, a five-pointed star prism
  whose points are thin (a few mean free paths of marble) and whose core is
  thick;
* ``radiator``: a cylindrical core with thin radial fins (fins);
* ``pagoda``: a surface of revolution, a thick core carrying thin plates;
* ``urchin``: a body with six tapering limbs (limbs), the Lucy stand-in of
  the base scene (thin limbs and a thick body).

Every mesh is closed, two-manifold and oriented with outward normals
(checked by :func:`mesh_volume_mm3` > 0 and in ``tests/test_study_scenes.py``),
which Mitsuba needs for a medium bounded by a dielectric. A user mesh (PLY
or OBJ) is loaded by Mitsuba directly (``renderer.study_scenes``).

:func:`write_ply` writes binary little-endian PLY, which Mitsuba's ``ply``
plugin reads.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["TriangleMesh", "SHAPES", "procedural_mesh", "write_ply", "mesh_volume_mm3", "pagoda",
           "star_prism", "finned_prism", "lathe", "limbed_body"]


@dataclass(frozen=True)
class TriangleMesh:
    """Vertices (n, 3) in mm and faces (m, 3) of vertex indices, counter-clockwise seen from outside."""

    vertices_mm: np.ndarray
    faces: np.ndarray

    def scaled_to_height(self, height_mm: float) -> "TriangleMesh":
        z = self.vertices_mm[:, 2]
        s = float(height_mm) / float(z.max() - z.min())
        v = self.vertices_mm.copy()
        v[:, 2] -= z.min()
        return TriangleMesh(v * s, self.faces)


def mesh_volume_mm3(mesh: TriangleMesh) -> float:
    """Signed volume (divergence theorem): positive for a closed mesh with outward normals."""
    v = mesh.vertices_mm[mesh.faces]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def _prism(polygon_xy: np.ndarray, height_mm: float, rings: int = 1) -> TriangleMesh:
    """Extrude a polygon that is star-shaped about the origin (counter-clockwise) to a closed prism."""
    n = len(polygon_xy)
    zs = np.linspace(0.0, height_mm, rings + 1)
    ring_vertices = [np.column_stack([polygon_xy, np.full(n, z)]) for z in zs]
    vertices = np.concatenate(ring_vertices + [np.array([[0.0, 0.0, 0.0], [0.0, 0.0, height_mm]])])
    bottom_c, top_c = len(vertices) - 2, len(vertices) - 1
    faces = []
    for r in range(rings):
        a, b = r * n, (r + 1) * n
        for i in range(n):
            j = (i + 1) % n
            faces.append((a + i, a + j, b + j))
            faces.append((a + i, b + j, b + i))
    top = rings * n
    for i in range(n):
        j = (i + 1) % n
        faces.append((bottom_c, j, i))
        faces.append((top_c, top + i, top + j))
    return TriangleMesh(vertices, np.asarray(faces, dtype=np.int64))


def star_prism(points: int = 5, outer_mm: float = 9.0, inner_mm: float = 3.6, height_mm: float = 22.0,
               edge_samples: int = 6) -> TriangleMesh:
    """The star-shaped candle (Fig. 4): a prism on a ``points``-pointed star."""
    corners = []
    for k in range(2 * points):
        r = outer_mm if k % 2 == 0 else inner_mm
        a = math.pi * k / points + math.pi / 2
        corners.append((r * math.cos(a), r * math.sin(a)))
    corners = np.asarray(corners)
    poly = []
    for k in range(len(corners)):  # subdivide edges so the side walls are not long slivers
        p, q = corners[k], corners[(k + 1) % len(corners)]
        for t in np.arange(edge_samples) / edge_samples:
            poly.append(p + t * (q - p))
    return _prism(np.asarray(poly), height_mm, rings=8)


def finned_prism(fins: int = 8, core_mm: float = 4.0, fin_length_mm: float = 6.0,
                 fin_thickness_mm: float = 1.0, height_mm: float = 20.0, arc_samples: int = 6) -> TriangleMesh:
    """A cylinder of radius ``core_mm`` with ``fins`` thin radial fins (a radiator).

    The cross-section is walked counter-clockwise: out along a fin's trailing
    side, back along its leading side, then along the core's arc to the next
    fin. It is star-shaped about the axis (every ray from the axis crosses
    the boundary once), so the caps are fans from the centre.
    """
    half = fin_thickness_mm / 2.0
    if not 0.0 < half < core_mm * math.sin(math.pi / fins):
        raise ValueError(f"`fin_thickness_mm` = {fin_thickness_mm} must be in (0, "
                         f"{2 * core_mm * math.sin(math.pi / fins):.3g}) for {fins} fins on a "
                         f"{core_mm} mm core")
    r0 = math.sqrt(core_mm * core_mm - half * half)
    tip = core_mm + fin_length_mm
    da = math.asin(half / core_mm)
    poly = []
    for k in range(fins):
        a = 2 * math.pi * k / fins
        u = np.array([math.cos(a), math.sin(a)])
        v = np.array([-math.sin(a), math.cos(a)])
        for r in np.linspace(r0, tip, 5):
            poly.append(r * u - half * v)
        for r in np.linspace(tip, r0, 5):
            poly.append(r * u + half * v)
        a_next = 2 * math.pi * (k + 1) / fins
        for b in np.linspace(a + da, a_next - da, arc_samples + 2)[1:-1]:
            poly.append(core_mm * np.array([math.cos(b), math.sin(b)]))
    return _prism(np.asarray(poly), height_mm, rings=8)


def lathe(profile_rz_mm: np.ndarray, segments: int = 48) -> TriangleMesh:
    """Surface of revolution of a profile (r, z), z increasing, r > 0, closed by the two poles."""
    prof = np.asarray(profile_rz_mm, dtype=np.float64)
    if prof.ndim != 2 or prof.shape[1] != 2 or np.any(prof[:, 0] <= 0) or np.any(np.diff(prof[:, 1]) < 0):
        raise ValueError("`profile_rz_mm` must be (k, 2) with r > 0 and z non-decreasing")
    phi = 2 * math.pi * np.arange(segments) / segments
    rings = [np.column_stack([r * np.cos(phi), r * np.sin(phi), np.full(segments, z)]) for r, z in prof]
    vertices = np.concatenate(rings + [np.array([[0.0, 0.0, prof[0, 1]], [0.0, 0.0, prof[-1, 1]]])])
    bottom_c, top_c = len(vertices) - 2, len(vertices) - 1
    faces = []
    for k in range(len(prof) - 1):
        a, b = k * segments, (k + 1) * segments
        for i in range(segments):
            j = (i + 1) % segments
            faces.append((a + i, a + j, b + j))
            faces.append((a + i, b + j, b + i))
    top = (len(prof) - 1) * segments
    for i in range(segments):
        j = (i + 1) % segments
        faces.append((bottom_c, j, i))
        faces.append((top_c, top + i, top + j))
    return TriangleMesh(vertices, np.asarray(faces, dtype=np.int64))


def pagoda(plates: int = 3, core_mm: float = 3.5, plate_mm: float = 9.0, plate_thickness_mm: float = 1.0,
           height_mm: float = 22.0, segments: int = 48) -> TriangleMesh:
    """A thick core carrying ``plates`` thin horizontal plates (Sec. 4.2's "thin plates"), by :func:`lathe`."""
    profile = [(core_mm + 1.5, 0.0), (core_mm + 1.5, 2.0), (core_mm, 3.0)]
    gap = (height_mm - 3.0 - 2.0) / plates
    for k in range(plates):
        z = 3.0 + (k + 0.6) * gap
        r = plate_mm * (1.0 - 0.2 * k / max(plates - 1, 1))
        bevel = min(0.4, plate_thickness_mm / 2)
        profile += [(core_mm, z - bevel - 0.3), (r - bevel, z - plate_thickness_mm / 2),
                    (r, z - plate_thickness_mm / 2 + bevel), (r, z + plate_thickness_mm / 2 - bevel),
                    (r - bevel, z + plate_thickness_mm / 2), (core_mm, z + bevel + 0.3)]
    profile += [(core_mm, height_mm - 2.0), (core_mm * 0.6, height_mm - 0.5), (0.8, height_mm)]
    return lathe(np.asarray(profile), segments)


def limbed_body(limbs: int = 6, body_mm: float = 6.0, limb_mm: float = 6.0, limb_width_rad: float = 0.3,
                resolution: int = 64, seed: int = 3) -> TriangleMesh:
    """A body with tapering limbs: a sphere of radius ``body_mm`` displaced radially.

    r(w) = body_mm + limb_mm * sum_k exp(-(angle(w, d_k) / limb_width_rad)^2 / 2)^2 over limb
    directions d_k (a fixed, seeded, roughly even spread; none pointing down
    so the body rests on its base). The limbs thin to about a millimetre near
    their tips (thin parts); the body is thick. Star-shaped, so displacement
    of a UV sphere keeps the mesh closed and oriented.
    """
    rng = np.random.default_rng(seed)
    dirs = []
    golden = math.pi * (3.0 - math.sqrt(5.0))
    for k in range(limbs):
        z = 0.85 - 1.25 * (k + 0.5) / limbs  # from near the top to slightly below the equator
        rr = math.sqrt(1 - z * z)
        a = golden * k + rng.uniform(-0.2, 0.2)
        dirs.append((rr * math.cos(a), rr * math.sin(a), z))
    dirs = np.asarray(dirs)
    n_theta, n_phi = resolution, 2 * resolution
    theta = math.pi * (np.arange(1, n_theta) / n_theta)
    phi = 2 * math.pi * np.arange(n_phi) / n_phi
    t, p = np.meshgrid(theta, phi, indexing="ij")
    w = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)
    ang = np.arccos(np.clip(w @ dirs.T, -1.0, 1.0))
    bump = np.exp(-0.5 * (ang / limb_width_rad) ** 2).max(axis=-1)
    r = body_mm + limb_mm * bump ** 2
    verts = (w * r[..., None]).reshape(-1, 3)
    north = np.array([[0.0, 0.0, body_mm + limb_mm * float(np.exp(-0.5 * (np.arccos(np.clip(dirs[:, 2], -1, 1)) / limb_width_rad) ** 2).max()) ** 2]])
    south = np.array([[0.0, 0.0, -body_mm]])
    vertices = np.concatenate([verts, north, south])
    n_c, s_c = len(vertices) - 2, len(vertices) - 1
    faces = []
    rows = n_theta - 1
    for i in range(rows - 1):
        for j in range(n_phi):
            jj = (j + 1) % n_phi
            a, b, c, d = i * n_phi + j, i * n_phi + jj, (i + 1) * n_phi + j, (i + 1) * n_phi + jj
            faces.append((a, c, d))
            faces.append((a, d, b))
    last = (rows - 1) * n_phi
    for j in range(n_phi):
        jj = (j + 1) % n_phi
        faces.append((n_c, j, jj))
        faces.append((s_c, last + jj, last + j))
    faces = np.asarray(faces, dtype=np.int64)
    mesh = TriangleMesh(vertices, faces)
    if mesh_volume_mm3(mesh) < 0:
        mesh = TriangleMesh(vertices, faces[:, ::-1].copy())
    # flatten the base a little so it stands: shift to rest on z = 0
    v = mesh.vertices_mm.copy()
    v[:, 2] -= v[:, 2].min()
    return TriangleMesh(v, mesh.faces)


#: Procedural shapes by name: a builder and the height (mm) it is scaled to.
SHAPES = {
    "candle": (star_prism, 22.0),
    "radiator": (finned_prism, 20.0),
    "pagoda": (pagoda, 22.0),
    "urchin": (limbed_body, 22.0),
}


def procedural_mesh(name: str) -> TriangleMesh:
    """The procedural shape ``name`` (one of :data:`SHAPES`), resting on z = 0, centred on the z axis."""
    if name not in SHAPES:
        raise ValueError(f"unknown shape {name!r}; procedural shapes: {', '.join(SHAPES)} "
                         "(or give a .ply/.obj file)")
    build, height = SHAPES[name]
    mesh = build().scaled_to_height(height)
    v = mesh.vertices_mm.copy()
    v[:, :2] -= 0.5 * (v[:, :2].max(axis=0) + v[:, :2].min(axis=0))
    return TriangleMesh(v, mesh.faces)


def write_ply(mesh: TriangleMesh, path: str | os.PathLike) -> Path:
    """Write ``mesh`` as binary little-endian PLY (float32 vertices, int32 faces), atomically."""
    path = Path(path)
    v = np.ascontiguousarray(mesh.vertices_mm, dtype="<f4")
    f = np.ascontiguousarray(mesh.faces, dtype="<i4")
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    face_records = np.empty(len(f), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face_records["n"] = 3
    face_records["idx"] = f
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(face_records.tobytes())
    os.replace(tmp, path)
    return path
