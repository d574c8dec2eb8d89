"""Mass properties: raw moments, the print-aware density model, and checks that fail loudly.

A body's mass properties are kept as *raw moments* about its frame origin: mass m, first moment
m·c and second moment Σ = ∫ r rᵀ dm. Raw moments add across parts and are polynomials in a link
length, which is what makes them cheap to tabulate (`geometry.mass_table`). `MassProps` (mass, CoM,
inertia about the CoM) is derived from them.

Print-aware density: a slicer prints perimeters and top/bottom layers solid and fills the core at the
infill fraction f. With the solid S and the core C (the profile offset inward by the walls,
`geometry.solids`), the printed part is ρ·(S − (1 − f)·C): mass, first and second moments alike.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from geometry.errors import SolidError


@dataclasses.dataclass(frozen=True)
class Moments:
    """Raw moments about a frame origin: mass (kg), first (kg m), second Σ = ∫ r rᵀ dm (kg m²)."""

    mass: float
    first: np.ndarray  # (3,)
    second: np.ndarray  # (3, 3)

    def __add__(self, other: "Moments") -> "Moments":
        return Moments(self.mass + other.mass, self.first + other.first, self.second + other.second)

    def scaled(self, k: float) -> "Moments":
        return Moments(self.mass * k, self.first * k, self.second * k)

    def moved(self, offset: np.ndarray) -> "Moments":
        """The same body with its frame origin moved by -offset (body translated by +offset)."""
        o = np.asarray(offset, dtype=np.float64)
        first = self.first + self.mass * o
        second = self.second + np.outer(self.first, o) + np.outer(o, self.first) + self.mass * np.outer(o, o)
        return Moments(self.mass, first, second)

    def mirrored_y(self) -> "Moments":
        flip = np.diag([1.0, -1.0, 1.0])
        return Moments(self.mass, flip @ self.first, flip @ self.second @ flip)

    def props(self, what: str = "body") -> "MassProps":
        return MassProps.from_moments(self, what)


@dataclasses.dataclass(frozen=True)
class MassProps:
    """Mass (kg), centre of mass (m, part frame) and inertia about the CoM (kg m², part axes)."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @classmethod
    def from_moments(cls, m: Moments, what: str = "body") -> "MassProps":
        if not m.mass > 0 or not np.isfinite(m.mass):
            raise SolidError(f"{what}: mass {m.mass!r} is not positive")
        com = m.first / m.mass
        sigma_c = m.second - m.mass * np.outer(com, com)
        inertia = np.trace(sigma_c) * np.eye(3) - sigma_c
        props = cls(float(m.mass), com, 0.5 * (inertia + inertia.T))
        props.check(what)
        return props

    def to_moments(self) -> Moments:
        sigma_c = 0.5 * np.trace(self.inertia) * np.eye(3) - self.inertia
        return Moments(self.mass, self.mass * self.com,
                       sigma_c + self.mass * np.outer(self.com, self.com))

    def check(self, what: str) -> None:
        """Refuse a degenerate inertia: not symmetric positive definite or violating the triangle rule."""
        evals = np.linalg.eigvalsh(self.inertia)
        scale = max(float(evals.max()), 1e-30)
        if not np.all(np.isfinite(self.inertia)) or evals.min() <= 1e-9 * scale:
            raise SolidError(f"{what}: inertia is not positive definite (principal values {evals})")
        a, b, c = np.sort(evals)
        if a + b < c * (1 - 1e-9):
            raise SolidError(f"{what}: principal inertias {evals} violate the triangle inequality")

    def principal(self) -> tuple[np.ndarray, np.ndarray]:
        """Principal moments (ascending) and the rotation whose columns are the principal axes."""
        evals, evecs = np.linalg.eigh(self.inertia)
        if np.linalg.det(evecs) < 0:
            evecs[:, 0] *= -1
        return evals, evecs

    def fullinertia(self) -> np.ndarray:
        """MuJoCo's fullinertia order: Ixx, Iyy, Izz, Ixy, Ixz, Iyz."""
        i = self.inertia
        return np.array([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])


def box_moments(mass: float, size: np.ndarray, centre: np.ndarray) -> Moments:
    """A uniform box (a bought part whose datasheet gives only mass and size)."""
    size = np.asarray(size, dtype=np.float64)
    sigma = np.diag(size**2 / 12.0) * mass
    return Moments(mass, np.zeros(3), sigma).moved(np.asarray(centre, dtype=np.float64))


def occ_moments(shape, length_scale: float = 1e-3) -> Moments:
    """Raw moments of a unit-density OCC solid, lengths scaled (mm → m by default); mass = volume."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape.wrapped, props)
    volume = props.Mass()
    if not volume > 0:
        raise SolidError(f"solid has non-positive volume {volume}")
    c = props.CentreOfMass()
    com = np.array([c.X(), c.Y(), c.Z()])
    mat = props.MatrixOfInertia()  # about the centre of mass
    inertia = np.array([[mat.Value(i, j) for j in (1, 2, 3)] for i in (1, 2, 3)])
    k = length_scale
    m = volume * k**3
    return MassProps(m, com * k, inertia * k**5).to_moments()


def printed_moments(solid: Moments, core: Moments | None, density: float, infill: float) -> Moments:
    """ρ·(S − (1 − f)·C) from unit-density moments of the solid and its core."""
    out = solid.scaled(density)
    if core is not None:
        out = out + core.scaled(-density * (1.0 - infill))
    return out


def mesh_moments(mesh, density: float = 1.0, what: str = "mesh") -> Moments:
    """Raw moments of a watertight triangle mesh (trimesh), refusing anything else."""
    if not mesh.is_watertight or not mesh.is_winding_consistent:
        raise SolidError(f"{what}: mesh is not watertight and consistently wound; refusing to use it")
    if not mesh.is_volume or mesh.volume <= 0:
        raise SolidError(f"{what}: mesh does not enclose a positive volume")
    mp = mesh.mass_properties
    props = MassProps(float(mp["volume"] * density), np.asarray(mp["center_mass"]),
                      np.asarray(mp["inertia"]) * density)
    props.check(what)
    return props.to_moments()
