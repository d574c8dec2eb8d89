"""Print orientation: each part lies on its largest flat face, centred on the configured bed.

The part's own frame is its joint frame (the frame the MJCF and the manifest's joint frames use). The
print frame is the bed's: z = 0 on the bed, x and y along the bed's edges, the part centred on the bed.
`PrintPose.part_from_print` maps print-frame points (mm) back to the joint frame, so a print file and
the simulation model can always be related; the MJCF builder meshes the part in its joint frame
itself and never reads these files.

Every leg part is a planar extrusion along its hinge axis or a solid of revolution about it, so its
largest flat face is a side face and printing it on that face puts every hole vertical and needs no
support. What hangs over air in that pose is measured from the mesh, not assumed.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from printable.checks import PrintabilityError

ON_BED_MM = 1e-3  # a face within this of the plane counts as lying on it
# A face whose outward normal is within 40° of straight down overhangs (a slicer's overhang threshold
# is 45-55° from the vertical; the pad's 45° chamfers are tessellated a little either side of 45°).
# A flat overhang narrower than MAX_UNSUPPORTED_WIDTH_MM prints as a short ledge without support.
OVERHANG_NORMAL_Z = -np.cos(np.radians(40.0))
MAX_UNSUPPORTED_WIDTH_MM = 3.0


@dataclasses.dataclass(frozen=True)
class PrintPose:
    part_from_print: np.ndarray  # (4, 4), mm: print-frame point -> joint-frame point
    bed_face_normal: np.ndarray  # (3,) outward normal, joint frame, of the face on the bed
    bed_face_area_mm2: float
    extents_mm: np.ndarray  # (3,) in the print frame
    overhang_area_mm2: float  # downward faces above the bed within 40° of horizontal
    overhang_width_mm: float  # widest such face (twice its largest inscribed radius)

    @property
    def print_from_part(self) -> np.ndarray:
        return np.linalg.inv(self.part_from_print)

    @property
    def needs_support(self) -> bool:
        return self.overhang_width_mm > MAX_UNSUPPORTED_WIDTH_MM

    def describe(self) -> str:
        axis = ("x", "y", "z")[int(np.argmax(np.abs(self.bed_face_normal)))]
        sign = "-" if self.bed_face_normal[int(np.argmax(np.abs(self.bed_face_normal)))] < 0 else "+"
        return f"on its {sign}{axis} face (joint-frame {axis} axis vertical)"

    def support_reason(self) -> str:
        if self.overhang_area_mm2 <= 0:
            return "nothing overhangs: every face above the bed is vertical, up or at most 50° from vertical"
        verdict = "needs support" if self.needs_support else "prints without support"
        return (f"{self.overhang_area_mm2:.0f} mm² faces down (within 40° of horizontal), at most "
                f"{self.overhang_width_mm:.1f} mm wide: {verdict} "
                f"(limit {MAX_UNSUPPORTED_WIDTH_MM:g} mm)")


def _supporting_facets(mesh) -> list[tuple[float, np.ndarray]]:
    """(area, outward normal) of the flat faces (coplanar facets or lone triangles) the whole part
    lies on one side of: the faces it can stand on."""
    groups = [(float(a), np.asarray(n), mesh.faces[f]) for a, n, f in
              zip(mesh.facets_area, mesh.facets_normal, mesh.facets)]
    in_facets = np.zeros(len(mesh.faces), dtype=bool)
    for f in mesh.facets:
        in_facets[f] = True
    for i in np.flatnonzero(~in_facets):
        groups.append((float(mesh.area_faces[i]), mesh.face_normals[i], mesh.faces[[i]]))
    out = []
    for area, normal, faces in groups:
        offset = float(mesh.vertices[faces[0, 0]] @ normal)
        if float((mesh.vertices @ normal).max()) <= offset + ON_BED_MM:
            out.append((area, normal))
    return out


def _overhang(mesh) -> tuple[float, float]:
    """Area and widest extent of the downward faces (within 40° of horizontal) that are not on the bed."""
    import shapely
    import trimesh

    down = (mesh.face_normals[:, 2] < OVERHANG_NORMAL_Z) & (mesh.triangles_center[:, 2] > ON_BED_MM)
    if not down.any():
        return 0.0, 0.0
    area = float(mesh.area_faces[down].sum())
    width = 0.0
    sub = mesh.submesh([np.flatnonzero(down)], append=True)
    for piece in sub.split(only_watertight=False):
        outline = trimesh.path.polygons.projected(piece, normal=[0, 0, 1])
        if outline is not None and not outline.is_empty:
            circle = shapely.maximum_inscribed_circle(outline, tolerance=0.01)
            width = max(width, 2.0 * float(shapely.length(circle)))
    return area, width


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
    laid = mesh.copy()
    laid.apply_transform(placed)
    overhang_area, overhang_width = _overhang(laid)
    return PrintPose(np.linalg.inv(placed), np.asarray(normal, dtype=np.float64), area, extents,
                     overhang_area, overhang_width)


def in_print_frame(mesh, pose: PrintPose):
    """A copy of the joint-frame mesh moved into the print frame."""
    out = mesh.copy()
    out.apply_transform(pose.print_from_part)
    return out
