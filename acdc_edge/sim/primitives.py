"""Analytic scene primitives, ray-cast in bulk with numpy.

Arrays are planar: a set of rays is D (3, ...) (the x, y, z world components, each an
array of the image's shape or of N points), points P (3, ...). Every primitive answers:

- ``intersect(o, D) -> (t, face)``: for rays x(t) = o + t * D (o (3,) world origin) the
  smallest t > EPS at which the ray meets the surface, float32 with +inf where it misses,
  and a uint8 face code per ray (which face or side was hit). The renderer builds D
  with a camera-z component of 1, so t is the depth z of the hit in the camera.
- ``surface(P, face) -> (normals (3, ...), albedo (...))`` at hit points.
- ``aabb()``: a world bounding box ((2, 3) lo/hi, or None when unbounded), so that the
  renderer casts only the rays of the image rectangle the primitive covers.

World frame: z up, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from acdc_edge.sim.materials import FAR, Material

EPS = np.float32(1e-4)  # metres: hits closer than this along the ray are ignored
INF = np.float32(np.inf)
F32 = np.float32


def _inv(d: np.ndarray) -> np.ndarray:
    """1 / d; +-inf for zero components (a ray parallel to a slab never crosses it)."""
    with np.errstate(divide="ignore"):
        return np.divide(F32(1.0), d, dtype=np.float32)


def typical(footprint: np.ndarray | None, mask: np.ndarray | None = None) -> float | None:
    """A robust typical value (median of a subsample) of the per-pixel footprint (metres
    of surface per pixel), over ``mask`` when given; None without footprints."""
    if footprint is None:
        return None
    fp = np.asarray(footprint)
    if fp.ndim == 2:
        fp, mask = fp[::8, ::8], None if mask is None else mask[::8, ::8]
    else:
        step = max(fp.size // 256, 1)
        fp, mask = fp[::step], None if mask is None else mask[::step]
    vals = fp if mask is None else fp[mask]
    vals = vals[np.isfinite(vals)]
    return float(np.median(vals)) if vals.size else None


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Plane:
    """An infinite two-sided plane through ``point`` with ``normal``."""

    point: np.ndarray
    normal: np.ndarray
    material: Material = field(default_factory=Material)

    def __post_init__(self) -> None:
        self.point = np.asarray(self.point, dtype=np.float64)
        n = np.asarray(self.normal, dtype=np.float64)
        self.normal = n / np.linalg.norm(n)
        helper = np.array([0.0, 0.0, 1.0]) if abs(self.normal[2]) < 0.9 else np.array([1.0, 0, 0])
        u = np.cross(helper, self.normal)
        self._u = u / np.linalg.norm(u)
        self._v = np.cross(self.normal, self._u)

    @property
    def shiny(self) -> bool:
        return self.material.shiny

    def aabb(self) -> np.ndarray | None:
        return None

    def intersect(self, o: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.normal
        denom = F32(n[0]) * D[0] + F32(n[1]) * D[1] + F32(n[2]) * D[2]
        num = F32(n @ (self.point - o))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / denom
        t = np.where(np.isfinite(t) & (t > EPS), t, INF).astype(np.float32)
        return t, np.zeros(t.shape, np.uint8)

    def surface(self, P, face: np.ndarray, footprint: np.ndarray | None = None):
        rel = [P[i] - F32(self.point[i]) for i in range(3)]
        s = sum(F32(self._u[i]) * rel[i] for i in range(3))
        t = sum(F32(self._v[i]) * rel[i] for i in range(3))
        shape = np.shape(P[0])
        normals = [np.full(shape, self.normal[i], np.float32) for i in range(3)]
        return normals, self.material.albedo_at(s, t, typical(footprint))


@dataclass
class Box:
    """A solid box: centre (3,), half sizes (3,), rotated by ``yaw`` about the world z."""

    center: np.ndarray
    half: np.ndarray
    material: Material = field(default_factory=Material)
    yaw: float = 0.0

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, dtype=np.float64)
        self.half = np.asarray(self.half, dtype=np.float64)
        if np.any(self.half <= 0):
            raise ValueError(f"box half sizes must be > 0, got {self.half}")
        self._R = _yaw_matrix(self.yaw)

    @property
    def shiny(self) -> bool:
        return self.material.shiny

    def aabb(self) -> np.ndarray:
        ext = np.abs(self._R) @ self.half
        return np.stack([self.center - ext, self.center + ext])

    def _to_local(self, v: np.ndarray) -> list[np.ndarray]:
        """Planar world vectors (3, ...) -> local components [x, y, z] (R^T v)."""
        if self.yaw == 0.0:
            return [v[0], v[1], v[2]]
        c, s = F32(self._R[0, 0]), F32(self._R[1, 0])
        return [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]

    def intersect(self, o: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o_l = self._R.T @ (o - self.center)
        D_l = self._to_local(D)
        t_near = t_far = face = None
        with np.errstate(invalid="ignore"):
            for a in range(3):
                inv = _inv(D_l[a])
                h, oa = F32(self.half[a]), F32(o_l[a])
                t1 = (-h - oa) * inv
                t2 = (h - oa) * inv
                lo = np.minimum(t1, t2)
                # Face code 2 * axis + 1 for the + face (entered travelling towards -axis).
                code = (D_l[a] < 0).view(np.uint8) + np.uint8(2 * a)
                if t_near is None:
                    t_near, t_far, face = lo, np.maximum(t1, t2), code
                else:
                    better = lo > t_near
                    np.copyto(t_near, lo, where=better)
                    np.copyto(face, code, where=better)
                    np.minimum(t_far, np.maximum(t1, t2), out=t_far)
            hit = (t_near <= t_far) & (t_near > EPS)
        t = np.where(hit, t_near, INF)
        return t, face

    def surface(self, P, face: np.ndarray, footprint: np.ndarray | None = None):
        rel = [P[i] - F32(self.center[i]) for i in range(3)]
        P_l = self._to_local(rel)
        axis = face // 2
        sign = np.where(face % 2 == 1, F32(1.0), F32(-1.0))
        n_l = [np.where(axis == a, sign, F32(0.0)) for a in range(3)]
        c, s = F32(self._R[0, 0]), F32(self._R[1, 0])
        normals = [c * n_l[0] - s * n_l[1], s * n_l[0] + c * n_l[1], n_l[2]]
        # Texture coordinates: the two local coordinates in the face's plane.
        s_tex = np.where(axis == 0, P_l[1], P_l[0]) + F32(3.0) * axis
        t_tex = np.where(axis == 2, P_l[1], P_l[2])
        return normals, self.material.albedo_at(s_tex, t_tex, typical(footprint))


@dataclass
class Cylinder:
    """A capped vertical cylinder: axis through (x, y), radius, from z0 to z1."""

    x: float
    y: float
    radius: float
    z0: float
    z1: float
    material: Material = field(default_factory=Material)

    def __post_init__(self) -> None:
        if self.radius <= 0 or self.z1 <= self.z0:
            raise ValueError(
                f"cylinder needs radius > 0 and z1 > z0, got {self.radius}, {self.z0}..{self.z1}"
            )

    @property
    def shiny(self) -> bool:
        return self.material.shiny

    def aabb(self) -> np.ndarray:
        r = self.radius
        return np.array([[self.x - r, self.y - r, self.z0], [self.x + r, self.y + r, self.z1]])

    def intersect(self, o: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ox, oy, oz = F32(o[0] - self.x), F32(o[1] - self.y), F32(o[2])
        dx, dy, dz = D[0], D[1], D[2]
        a = dx * dx + dy * dy
        b = F32(2.0) * (ox * dx + oy * dy)
        c = F32(ox * ox + oy * oy - self.radius**2)
        disc = b * b - F32(4.0) * a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            t_side = (-b - np.sqrt(disc)) / (F32(2.0) * a)
        z_side = oz + t_side * dz
        ok = (disc >= 0) & (t_side > EPS) & (z_side >= self.z0) & (z_side <= self.z1)
        t = np.where(ok, t_side, INF).astype(np.float32)
        face = np.zeros(t.shape, np.uint8)
        inv_dz = _inv(dz)
        r2 = F32(self.radius**2)
        for code, zc in ((1, self.z0), (2, self.z1)):
            t_cap = (F32(zc) - oz) * inv_dz
            px, py = ox + t_cap * dx, oy + t_cap * dy
            cap = (t_cap > EPS) & (px * px + py * py <= r2) & (t_cap < t)
            t[cap] = t_cap[cap]
            face[cap] = code
        return t, face

    def surface(self, P, face: np.ndarray, footprint: np.ndarray | None = None):
        rx, ry = P[0] - F32(self.x), P[1] - F32(self.y)
        side = face == 0
        inv_r = F32(1.0 / self.radius)
        normals = [
            np.where(side, rx * inv_r, F32(0.0)),
            np.where(side, ry * inv_r, F32(0.0)),
            np.where(side, F32(0.0), np.where(face == 2, F32(1.0), F32(-1.0))),
        ]
        s = np.where(side, np.arctan2(ry, rx) * F32(self.radius), rx)
        t = np.where(side, P[2], ry)
        return normals, self.material.albedo_at(s, t, typical(footprint))


@dataclass
class Sphere:
    """A sphere: centre (3,), radius."""

    center: np.ndarray
    radius: float
    material: Material = field(default_factory=Material)

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, dtype=np.float64)
        if self.radius <= 0:
            raise ValueError(f"sphere radius must be > 0, got {self.radius}")

    @property
    def shiny(self) -> bool:
        return self.material.shiny

    def aabb(self) -> np.ndarray:
        return np.stack([self.center - self.radius, self.center + self.radius])

    def intersect(self, o: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        oc = (o - self.center).astype(np.float32)
        a = D[0] * D[0] + D[1] * D[1] + D[2] * D[2]
        b = F32(2.0) * (oc[0] * D[0] + oc[1] * D[1] + oc[2] * D[2])
        c = F32(oc @ oc - self.radius**2)
        disc = b * b - F32(4.0) * a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / (F32(2.0) * a)
        t = np.where((disc >= 0) & (t > EPS), t, INF).astype(np.float32)
        return t, np.zeros(t.shape, np.uint8)

    def surface(self, P, face: np.ndarray, footprint: np.ndarray | None = None):
        rel = [P[i] - F32(self.center[i]) for i in range(3)]
        normals = [r * F32(1.0 / self.radius) for r in rel]
        lon = np.arctan2(rel[1], rel[0])
        lat = np.arcsin(np.clip(normals[2], -1.0, 1.0))
        return normals, self.material.albedo_at(
            lon * F32(self.radius), lat * F32(self.radius), typical(footprint)
        )


@dataclass(frozen=True)
class Opening:
    """A rectangular hole (door, window) in a room wall leading to far space.

    ``axis`` (0 = x, 1 = y) and ``side`` (0 = the low wall, 1 = the high wall) pick the
    wall; (a0, a1) spans the other horizontal coordinate and (z0, z1) the height, metres.
    """

    axis: int
    side: int
    a0: float
    a1: float
    z0: float
    z1: float


@dataclass
class Room:
    """The inside of an axis-aligned box [lo, hi] seen from within, with openings.

    ``materials`` holds six materials in face order (x-lo, x-hi, y-lo, y-hi, floor,
    ceiling). Rays through an opening continue to the walls of a box ``far`` metres
    larger on every side (far space, beyond the projector's reach); their face codes are
    6..11.
    """

    lo: np.ndarray
    hi: np.ndarray
    materials: tuple[Material, ...]
    openings: tuple[Opening, ...] = ()
    far: float = 20.0
    far_material: Material = FAR
    shiny = False

    def __post_init__(self) -> None:
        self.lo = np.asarray(self.lo, dtype=np.float64)
        self.hi = np.asarray(self.hi, dtype=np.float64)
        if len(self.materials) != 6:
            raise ValueError(f"room needs 6 face materials, got {len(self.materials)}")
        if np.any(self.hi <= self.lo):
            raise ValueError(f"room needs hi > lo, got {self.lo} .. {self.hi}")

    def aabb(self) -> np.ndarray | None:
        return None

    @staticmethod
    def _exit(o, D, lo, hi) -> tuple[np.ndarray, np.ndarray]:
        """t at which rays from inside [lo, hi] leave it, and the exit face code."""
        t = face = None
        for a in range(3):
            pos = D[a] > 0
            bound = np.where(pos, F32(hi[a] - o[a]), F32(lo[a] - o[a]))
            with np.errstate(divide="ignore"):
                ta = np.divide(bound, D[a], dtype=np.float32)
            code = pos.view(np.uint8) + np.uint8(2 * a)
            if t is None:
                t, face = ta, code
            else:
                better = ta < t
                np.copyto(t, ta, where=better)
                np.copyto(face, code, where=better)
        return t, face

    def intersect(self, o: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t, face = self._exit(o, D, self.lo, self.hi)
        if self.openings:
            through = np.zeros(t.shape, dtype=bool)
            for op in self.openings:
                code = 2 * op.axis + op.side
                m = face == code
                if not m.any():
                    continue
                other = 1 - op.axis
                with np.errstate(invalid="ignore"):  # t = inf along a ray parallel to an
                    # axis: inf * 0 is NaN, which no opening's bounds hold
                    p_other = F32(o[other]) + t * D[other]
                    p_z = F32(o[2]) + t * D[2]
                m &= (p_other >= op.a0) & (p_other <= op.a1) & (p_z >= op.z0) & (p_z <= op.z1)
                through |= m
            if through.any():
                Dt = D[:, through]
                t_far, f_far = self._exit(o, Dt, self.lo - self.far, self.hi + self.far)
                t[through] = t_far
                face[through] = f_far + 6
        return np.where(t > EPS, t, INF).astype(np.float32), face

    def surface(self, P, face: np.ndarray, footprint: np.ndarray | None = None):
        f6 = face % np.uint8(6)
        # Normals into the room: +axis for the low faces (even codes), -axis for the high.
        normals = [
            ((f6 == 2 * a).view(np.int8) - (f6 == 2 * a + 1).view(np.int8)).astype(np.float32)
            for a in range(3)
        ]
        albedo = np.empty(face.shape, np.float32)
        counts = np.bincount(face.ravel(), minlength=12)
        for f, m in enumerate((*self.materials, *[self.far_material] * 6)):
            if counts[f] == 0:
                continue
            sel = face == f
            if m.texture == "flat" or m.contrast == 0.0:
                np.copyto(albedo, np.float32(m.albedo), where=sel)
                continue
            # Texture coordinates: the two world coordinates in the face's plane.
            axis = (f % 6) // 2
            s, t = P[1] if axis == 0 else P[0], P[1] if axis == 2 else P[2]
            if face.ndim == 2:  # an image region: look the texture up densely in the
                box = _bounding_box(sel)  # face's bounding rectangle
                sub = m.albedo_at(s[box], t[box], typical(footprint, sel))
                np.copyto(albedo[box], sub, where=sel[box])
            else:
                albedo[sel] = m.albedo_at(s[sel], t[sel], typical(footprint, sel))
        return normals, albedo


def _bounding_box(mask: np.ndarray) -> tuple[slice, slice]:
    """The smallest (rows, cols) slices holding every True of a 2-D mask."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)
