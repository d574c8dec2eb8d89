"""Print orientation: each part lies on its largest flat face, centred on the configured bed.

The part's own frame is its joint frame (the frame the MJCF and the manifest's joint frames use). The
print frame is the bed's: z = 0 on the bed, x and y along the bed's edges, the part centred on the bed.
`PrintPose.part_from_print` maps print-frame points (mm) back to the joint frame, so a print file and
the simulation model can always be related; the MJCF builder meshes the part in its joint frame
itself and never reads these files.

Every leg part is a planar extrusion along its hinge axis or a solid of revolution about it, so its
largest flat face is a side face and printing it on that face puts every hole vertical and needs no
support. What hangs over air in that pose is found as the slicer finds it (`support_need`), not assumed.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from printable.checks import PrintabilityError

ON_BED_MM = 1e-3  # a face within this of the plane counts as lying on it
# An overhang region smaller than this (mm²) on one layer is numerical noise of the slices, not a ledge.
MIN_OVERHANG_MM2 = 0.05


@dataclasses.dataclass(frozen=True)
class SupportNeed:
    """What PrusaSlicer's automatic supports (support_material_threshold = 0) would support in this
    pose: per layer, what lies beyond the layer below grown by half the external perimeter's width."""

    needs_support: bool
    area_mm2: float  # the overhang regions over every layer
    width_mm: float  # widest region (twice its largest inscribed circle's radius)
    first_z_mm: float | None  # print height of the lowest supported layer
    layers: int  # layers with an overhang
    offset_mm: float  # half the external perimeter width: how far a layer may reach beyond the one below

    def reason(self) -> str:
        if not self.needs_support:
            return (f"no layer reaches more than {self.offset_mm:.3g} mm (half the external perimeter) beyond "
                    "the layer below: PrusaSlicer's automatic supports add none")
        return (f"{self.layers} layer(s) from z = {self.first_z_mm:.2f} mm reach beyond the layer below "
                f"(regions up to {self.width_mm:.1f} mm wide, {self.area_mm2:.0f} mm² in all): PrusaSlicer's "
                "automatic supports support them; its profile turns them on")

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class PrintPose:
    part_from_print: np.ndarray  # (4, 4), mm: print-frame point -> joint-frame point
    bed_face_normal: np.ndarray  # (3,) outward normal, joint frame, of the face on the bed
    bed_face_area_mm2: float
    extents_mm: np.ndarray  # (3,) in the print frame

    @property
    def print_from_part(self) -> np.ndarray:
        return np.linalg.inv(self.part_from_print)

    def describe(self) -> str:
        axis = ("x", "y", "z")[int(np.argmax(np.abs(self.bed_face_normal)))]
        sign = "-" if self.bed_face_normal[int(np.argmax(np.abs(self.bed_face_normal)))] < 0 else "+"
        return f"on its {sign}{axis} face (joint-frame {axis} axis vertical)"


def _supporting_facets(mesh) -> list[tuple[float, np.ndarray]]:
    """(area, outward normal) of the flat faces the whole part lies on one side of: the faces it can
    stand on. Each is a plane of the convex hull; its area is that of the mesh's faces lying in it."""
    hull = mesh.convex_hull
    normals = np.unique(np.round(hull.face_normals, 9), axis=0)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = (mesh.vertices @ normals.T).max(axis=0)
    facing = (mesh.face_normals @ normals.T) > 1.0 - 1e-6
    on_plane = (mesh.triangles_center @ normals.T) > offsets - ON_BED_MM
    inside = facing & on_plane
    areas = mesh.area_faces @ inside
    out = []
    for k in np.flatnonzero(areas > 0):
        n = (mesh.face_normals[inside[:, k]] * mesh.area_faces[inside[:, k], None]).sum(0)
        out.append((float(areas[k]), n / np.linalg.norm(n)))
    return out


def _section(mesh, z: float):
    """The mesh's cross-section at height z as a shapely (Multi)Polygon: the plane's segments
    (`trimesh.intersections.mesh_plane`), snapped to a 1 nm grid so the rings close, polygonised,
    nested rings alternating material and hole."""
    import shapely
    from shapely.geometry import Polygon
    from trimesh.intersections import mesh_plane

    lines = mesh_plane(mesh, plane_normal=[0.0, 0.0, 1.0], plane_origin=[0.0, 0.0, z])
    if len(lines) == 0:
        return Polygon()
    segments = shapely.linestrings(np.round(lines[:, :, :2], 6))
    rings = [Polygon(p.exterior) for p in shapely.get_parts(shapely.polygonize(segments.tolist()))]
    region = Polygon()
    for ring in sorted(rings, key=lambda p: -p.area):
        region = region.symmetric_difference(ring)
    return region


def support_need(mesh, layer_height_mm: float, first_layer_mm: float, external_width_mm: float) -> SupportNeed:
    """PrusaSlicer's automatic overhang test on the print-frame mesh: slice it at the middle of every
    layer (as the slicer does), and support what a layer has beyond the layer below grown by half the
    external perimeter's width (PrusaSlicer 2.5's rule when support_material_threshold is 0), grown back
    to the whole overhang. Bridges (spans held at both ends, which PrusaSlicer leaves unsupported by
    default) are counted as overhangs: no leg part has one."""
    import shapely

    top = float(mesh.bounds[1, 2])
    prints = [first_layer_mm]
    while prints[-1] + layer_height_mm / 2 < top:
        prints.append(prints[-1] + layer_height_mm)
    heights = [first_layer_mm] + [layer_height_mm] * (len(prints) - 1)
    zs = np.array([p - h / 2 for p, h in zip(prints, heights)])
    # A layer differs from the one below only where a face that is not vertical reaches between them.
    tri_z = mesh.triangles[:, :, 2]
    slanted = np.abs(mesh.face_normals[:, 2]) > 1e-9
    lo, hi = tri_z.min(1)[slanted], tri_z.max(1)[slanted]
    cache: dict[int, object] = {}

    def region(i: int):
        if i not in cache:
            cache[i] = _section(mesh, float(zs[i]))
        return cache[i]

    offset = external_width_mm / 2
    area, width, first, layers = 0.0, 0.0, None, 0
    for i in range(1, len(zs)):
        if not np.any((lo <= zs[i]) & (hi >= zs[i - 1])):
            continue
        here, below = region(i), region(i - 1)
        if here.is_empty:
            continue
        beyond = here.difference(below.buffer(offset, quad_segs=16))
        if beyond.area < MIN_OVERHANG_MM2:
            continue
        full = beyond.buffer(offset, quad_segs=16).intersection(here).difference(below)
        pieces = [g for g in getattr(full, "geoms", [full]) if g.area >= MIN_OVERHANG_MM2]
        if not pieces:
            continue
        layers += 1
        first = prints[i] if first is None else first
        area += float(sum(g.area for g in pieces))
        for g in pieces:
            if g.geom_type == "Polygon":
                circle = shapely.maximum_inscribed_circle(g, tolerance=0.01)
                width = max(width, 2.0 * float(shapely.length(circle)))
    return SupportNeed(layers > 0, area, width, first, layers, offset)


def print_pose(part: str, mesh, bed_mm: tuple[float, float, float]) -> PrintPose:
    """Lay the mesh (joint frame, mm) on its largest flat face, long side along the bed's long side,
    centred on the bed (`printable.checks.fits_bed` then checks it fits)."""
    import trimesh

    faces = _supporting_facets(mesh)
    if not faces:
        raise PrintabilityError(part, "print orientation", "the part has no flat face to stand on")
    # Largest face first; between faces of equal area (a symmetric part's two sides) the one facing -y,
    # then -z, then -x, so the pose does not depend on rounding.
    best = max(faces, key=lambda f: (round(f[0], 3), -f[1][1], -f[1][2], -f[1][0]))
    area, normal = best
    turn = trimesh.geometry.align_vectors(normal, [0.0, 0.0, -1.0])
    laid = mesh.copy()
    laid.apply_transform(turn)
    flat, size = trimesh.bounds.oriented_bounds_2D(laid.vertices[:, :2])
    yaw = np.eye(4)
    yaw[:2, :2], yaw[:2, 3] = flat[:2, :2], flat[:2, 2]
    long_x = bed_mm[0] >= bed_mm[1]
    if (size[0] >= size[1]) != long_x:
        quarter = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1])
        yaw = quarter @ yaw
    placed = yaw @ turn
    bounds = trimesh.transform_points(mesh.vertices, placed)
    lo, hi = bounds.min(0), bounds.max(0)
    centre = np.array([bed_mm[0] / 2 - (lo[0] + hi[0]) / 2, bed_mm[1] / 2 - (lo[1] + hi[1]) / 2, -lo[2]])
    placed = trimesh.transformations.translation_matrix(centre) @ placed
    extents = hi - lo
    return PrintPose(np.linalg.inv(placed), np.asarray(normal, dtype=np.float64), area, extents)


def in_print_frame(mesh, pose: PrintPose):
    """A copy of the joint-frame mesh moved into the print frame."""
    out = mesh.copy()
    out.apply_transform(pose.print_from_part)
    return out
