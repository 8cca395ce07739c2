"""The scene's camera: a pinhole looking from a position at a target (Z up, metres, radians), and what one pixel covers.

The camera frame: ``forward`` points from the position to the target, ``right = forward x Z``
(normalised), ``up = right x forward``. A point ``P`` at camera coordinates
``(X, Y, Z) = ((P - position) . right, (P - position) . up, (P - position) . forward)`` lands on
the pixel ``(u, v) = (W / 2 + f X / Z, H / 2 - f Y / Z)`` (``u`` to the right, ``v`` down, pixel
centres at half-integers) with the focal length in pixels ``f = (H / 2) / tan(vertical_fov / 2)``.

How far a small motion moves on screen: the Jacobian of the projection is
``(f / Z) [[1, 0, -X/Z], [0, 1, -Y/Z]]``, whose largest singular value is ``f R / Z^2`` (``R`` the
point's distance from the camera). So a displacement of ``delta`` metres moves a point by at most
``f R delta / Z^2`` pixels (to first order in ``delta / Z``); on the optical axis (``R = Z``) that is
``delta / metres_per_pixel(Z)``. :meth:`Camera.pixels_per_metre_bound` gives the bound over a
sphere (a tree's crown), which the level of detail uses to turn a pixel tolerance into metres.

Degrees exist only at the text edges (the scene file); this module takes radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from treesway.values import BadValueError, check_number

__all__ = ["Camera"]

_Z = np.array([0.0, 0.0, 1.0])


def _point(name: str, value) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise BadValueError(f"camera {name} must be 3 numbers [m], got {value!r}") from None
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise BadValueError(f"camera {name} must be 3 finite numbers [m], got {value!r}")
    return p


def _points(points) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape == (3,):
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3) [m], got {p.shape}")
    return p


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera, Z up.

    Attributes:
        position: [m] (3,) where the camera stands.
        target: [m] (3,) the point it looks at (not straight up or down from ``position``).
        vertical_fov: vertical field of view [rad], in (0, pi).
        width_px, height_px: image size [px].
        near: [m] points closer than this along the view axis are behind the image plane (not in view).
    """

    position: np.ndarray
    target: np.ndarray
    vertical_fov: float
    width_px: int = 1920
    height_px: int = 1080
    near: float = 0.05
    forward: np.ndarray = field(init=False, repr=False, compare=False)
    right: np.ndarray = field(init=False, repr=False, compare=False)
    up: np.ndarray = field(init=False, repr=False, compare=False)
    focal_px: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pos = _point("position", self.position)
        tgt = _point("target", self.target)
        fov = check_number(self.vertical_fov, "vertical_fov", unit="rad", minimum=0.0, maximum=math.pi, strict=True)
        if fov >= math.pi:
            raise BadValueError(f"vertical_fov must be < pi rad (180 degrees), got {self.vertical_fov!r}")
        w = check_number(self.width_px, "width_px", unit="px", minimum=1, integer=True)
        h = check_number(self.height_px, "height_px", unit="px", minimum=1, integer=True)
        near = check_number(self.near, "near", unit="m", minimum=0.0, strict=True)
        d = tgt - pos
        n = float(np.linalg.norm(d))
        if n < 1e-9:
            raise BadValueError(f"camera target must differ from its position, both are {pos.tolist()}")
        fwd = d / n
        r = np.cross(fwd, _Z)
        rn = float(np.linalg.norm(r))
        if rn < 1e-9:
            raise BadValueError("the camera looks straight up or down (target directly above or below the position): "
                                "the image's up direction is undefined; move the target sideways")
        right = r / rn
        up = np.cross(right, fwd)
        for name, value in (("position", pos), ("target", tgt), ("forward", fwd), ("right", right), ("up", up)):
            value = np.ascontiguousarray(value)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "vertical_fov", float(fov))
        object.__setattr__(self, "width_px", int(w))
        object.__setattr__(self, "height_px", int(h))
        object.__setattr__(self, "near", float(near))
        object.__setattr__(self, "focal_px", 0.5 * h / math.tan(0.5 * fov))

    # -- geometry ----------------------------------------------------------------------------------

    def camera_coordinates(self, points) -> np.ndarray:
        """(X right, Y up, Z forward) [m] of world ``points`` (n, 3) in the camera frame, (n, 3)."""
        d = _points(points) - self.position
        return np.stack([d @ self.right, d @ self.up, d @ self.forward], axis=1)

    def project(self, points) -> np.ndarray:
        """Pixel coordinates ``(u, v)`` (n, 2) of world ``points`` [m] (n, 3); NaN for points behind ``near``."""
        c = self.camera_coordinates(points)
        z = c[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = 0.5 * self.width_px + self.focal_px * c[:, 0] / z
            v = 0.5 * self.height_px - self.focal_px * c[:, 1] / z
        out = np.stack([u, v], axis=1)
        out[z < self.near] = np.nan
        return out

    def distance(self, point) -> np.ndarray | float:
        """Distance [m] from the camera of a point (3,) (a float) or of points (n, 3) (an array)."""
        p = np.asarray(point, dtype=np.float64)
        d = np.linalg.norm(_points(p) - self.position, axis=1)
        return float(d[0]) if p.ndim == 1 else d

    def metres_per_pixel(self, distance) -> np.ndarray | float:
        """World length [m] one pixel covers at ``distance`` [m] along the view axis: ``distance / f``."""
        d = np.asarray(distance, dtype=np.float64)
        if np.any(~np.isfinite(d)) or np.any(d < 0):
            raise BadValueError(f"distance must be finite and >= 0 m, got {distance!r}")
        out = d / self.focal_px
        return float(out) if out.ndim == 0 else out

    def in_view(self, points, *, margin_px: float = 0.0) -> np.ndarray:
        """True for each world point (n, 3) in front of the camera whose pixel lies in the image (widened by ``margin_px``)."""
        uv = self.project(points)
        with np.errstate(invalid="ignore"):
            return ((uv[:, 0] >= -margin_px) & (uv[:, 0] <= self.width_px + margin_px)
                    & (uv[:, 1] >= -margin_px) & (uv[:, 1] <= self.height_px + margin_px))

    def sphere_in_view(self, centre, radius) -> np.ndarray:
        """True for each sphere (centres (n, 3) [m], radii (n,) [m]) that may reach into the image.

        Conservative: the sphere is tested against the four side planes of the view pyramid and the
        near plane (a sphere near a corner of the pyramid may be called in view when it is not).
        """
        c = self.camera_coordinates(centre)
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), c.shape[:1])
        tx = 0.5 * self.width_px / self.focal_px  # tan of the half-angles
        ty = 0.5 * self.height_px / self.focal_px
        ok = c[:, 2] + r >= self.near
        for t, a in ((tx, 0), (ty, 1)):
            # side planes through the camera with normals (+-1, -t)/sqrt(1 + t^2) in the (a, Z) plane
            s = math.sqrt(1.0 + t * t)
            ok &= (c[:, a] - t * c[:, 2]) / s <= r
            ok &= (-c[:, a] - t * c[:, 2]) / s <= r
        return ok

    def pixels_per_metre_bound(self, centre, radius) -> np.ndarray:
        """Most pixels a one-metre (first-order) displacement of any point of each sphere moves on screen.

        ``f (R + r) / (Z - r)^2`` for a sphere at camera depth ``Z`` and distance ``R`` with radius
        ``r`` (module docstring); ``inf`` where the sphere reaches the near plane.
        """
        c = self.camera_coordinates(centre)
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), c.shape[:1])
        z = c[:, 2] - r
        big_r = np.linalg.norm(c, axis=1) + r
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(z > self.near, self.focal_px * big_r / np.maximum(z, self.near) ** 2, np.inf)
        return out

    def to_dict(self) -> dict:
        """Plain data (radians, metres, pixels)."""
        return {"position": self.position.tolist(), "target": self.target.tolist(),
                "verticalFov": self.vertical_fov, "width": self.width_px, "height": self.height_px, "near": self.near}
