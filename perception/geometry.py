"""Camera geometry over flat ground: projection, the ground-plane homography, pixel <-> ground.

Frames (DESIGN.md): ``base`` lies on the ground under the rear axle, x forward, y left, z up.
The camera's pose in ``base`` comes from the extrinsics file (``calibration.files.Extrinsics``,
the camera *body* frame: x along the optical axis, y left, z up); OpenCV projects in the
*optical* frame (x right, y down, z forward). Intrinsics and plumb-bob distortion come from a ROS
``camera_info`` YAML. Distortion is applied with ``cv2.projectPoints`` and removed with
``cv2.undistortPoints``; the homography ``H = K [r1 r2 t]`` maps ground points ``(x, y, 1)`` in
``base`` to *undistorted* pixels.

Pixel coordinates follow OpenCV: ``(u, v)`` with ``(0, 0)`` the centre of the top-left pixel.
World poses are planar ``(x, y, yaw)`` of ``base`` in the odometry frame (``VehicleState``).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from calibration.files import CameraInfo, Extrinsics, load_camera_info, load_extrinsics

Pose2D = tuple[float, float, float]  # (x, y, yaw) of base in the world/odometry frame

_FILL_SHIFT = 4  # fillPoly fixed-point bits: vertices at 1/16 pixel


def yaw_matrix(yaw: float) -> np.ndarray:
    """``(2, 2)`` rotation by ``yaw`` (CCW)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def base_to_world(points: np.ndarray, pose: Pose2D) -> np.ndarray:
    """``(N, 2)`` ground points in ``base`` at ``pose`` -> ``(N, 2)`` in the world frame."""
    x, y, yaw = pose
    return np.asarray(points, dtype=np.float64) @ yaw_matrix(yaw).T + np.array([x, y])


def world_to_base(points: np.ndarray, pose: Pose2D) -> np.ndarray:
    """``(N, 2)`` world ground points -> ``(N, 2)`` in ``base`` at ``pose``."""
    x, y, yaw = pose
    return (np.asarray(points, dtype=np.float64) - np.array([x, y])) @ yaw_matrix(yaw)


def clip_polygon(points: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Sutherland-Hodgman: keep the part of a polygon where ``points @ normal >= offset``.

    ``points`` is ``(M, D)`` (any dimension); returns ``(K, D)``, possibly empty. Written here
    because OpenCV only clips convex 2-D polygons against each other (``intersectConvexConvex``),
    and the near-plane clip is in 3-D.
    """
    if len(points) == 0:
        return points
    side = points @ normal - offset
    if np.all(side >= 0):  # fast paths: all kept, or all gone
        return points
    if np.all(side < 0):
        return points[:0]
    out = []
    for i in range(len(points)):
        j = (i + 1) % len(points)
        a, b, sa, sb = points[i], points[j], side[i], side[j]
        if sa >= 0:
            out.append(a)
        if (sa >= 0) != (sb >= 0):
            out.append(a + (b - a) * (sa / (sa - sb)))
    return np.array(out).reshape(-1, points.shape[1])


class CameraModel:
    """A calibrated camera on a vehicle: intrinsics, distortion and its pose in ``base``.

    Args:
        info: intrinsics and distortion (``CameraInfo``).
        extrinsics: the camera body frame's pose in ``base``.
        near_m: points closer than this along the optical axis count as behind the camera.
    """

    def __init__(self, info: CameraInfo, extrinsics: Extrinsics, near_m: float = 0.05) -> None:
        if near_m <= 0:
            raise ValueError(f"near_m must be > 0, got {near_m}")
        self.info = info
        self.extrinsics = extrinsics
        self.near_m = float(near_m)
        self.K = np.asarray(info.K, dtype=np.float64)
        self.dist = np.asarray(info.D, dtype=np.float64)
        self.width = int(info.width)
        self.height = int(info.height)
        R_base_cam = extrinsics.R_base_optical
        self.R_cam_base = R_base_cam.T  # p_cam = R_cam_base @ p_base + t_cam_base
        self.t_cam_base = -self.R_cam_base @ extrinsics.translation
        self.rvec = cv2.Rodrigues(self.R_cam_base)[0]
        self.has_distortion = bool(np.any(self.dist != 0))
        self._fov_box = self._normalised_fov_box()
        self._max_radius = self._monotonic_radius()

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def from_files(cls, camera_info: str | Path, extrinsics: str | Path, **kw) -> CameraModel:
        return cls(load_camera_info(camera_info), load_extrinsics(extrinsics), **kw)

    @classmethod
    def from_params(cls, width: int, height: int, fx: float, fy: float | None = None,
                    cx: float | None = None, cy: float | None = None,
                    dist: Sequence[float] | None = None, translation: Sequence[float] = (0.3, 0.0, 1.0),
                    rpy_deg: Sequence[float] = (0.0, 17.0, 0.0), **kw) -> CameraModel:
        """A camera from numbers (tests, simulation): principal point defaults to the centre."""
        fy = fx if fy is None else fy
        cx = (width - 1) / 2 if cx is None else cx
        cy = (height - 1) / 2 if cy is None else cy
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
        info = CameraInfo(width, height, K, np.zeros(5) if dist is None else np.asarray(dist, float))
        return cls(info, Extrinsics.from_rpy(translation, *rpy_deg), **kw)

    # -- frames ---------------------------------------------------------------------------------

    @property
    def position(self) -> np.ndarray:
        """``(3,)`` the camera centre in ``base``."""
        return self.extrinsics.translation

    def to_camera(self, points_base: np.ndarray) -> np.ndarray:
        """``(N, 3)`` base points -> ``(N, 3)`` optical-frame points."""
        return np.asarray(points_base, dtype=np.float64) @ self.R_cam_base.T + self.t_cam_base

    # -- projection -----------------------------------------------------------------------------

    def project(self, points_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project ``(N, 3)`` base points to ``(N, 2)`` distorted pixels.

        Returns ``(pixels, valid)``: ``valid`` (N,) is True where the point is in front of the
        camera (depth > ``near_m``), inside the distortion model's well-behaved radius, and
        inside the image. Pixels of invalid points are still computed but meaningless.
        """
        points = np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
        cam = self.to_camera(points)
        depth = cam[:, 2]
        in_front = depth > self.near_m
        safe = np.where(in_front, depth, 1.0)
        normalised = cam[:, :2] / safe[:, None]
        pixels = self._distort(normalised)
        valid = in_front & self._inside_fov(normalised) & self.in_image(pixels)
        return pixels, valid

    def in_image(self, pixels: np.ndarray) -> np.ndarray:
        """``(N,)`` True where the pixel centre-based coordinate lies inside the image."""
        u, v = pixels[:, 0], pixels[:, 1]
        return (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)

    def _distort(self, normalised: np.ndarray) -> np.ndarray:
        """``(N, 2)`` normalised image coordinates -> ``(N, 2)`` distorted pixels."""
        if len(normalised) == 0:
            return np.zeros((0, 2))
        rays = np.hstack([normalised, np.ones((len(normalised), 1))])
        pixels, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), self.K, self.dist)
        return pixels.reshape(-1, 2)

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """``(N, 2)`` distorted pixels -> ``(N, 2)`` normalised image coordinates."""
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        if len(pixels) == 0:
            return np.zeros((0, 2))
        return cv2.undistortPoints(pixels, self.K, self.dist).reshape(-1, 2)

    def elevation_deg(self, pixels: np.ndarray) -> np.ndarray:
        """``(N, 2)`` distorted pixels -> ``(N,)`` elevation of their viewing rays, in degrees above
        the plane of ``base`` (0 on the horizon of flat ground, negative towards the ground)."""
        normalised = self.undistort(pixels)
        rays = np.hstack([normalised, np.ones((len(normalised), 1))]) @ self.R_cam_base  # R_base_cam @ ray
        return np.degrees(np.arctan2(rays[:, 2], np.hypot(rays[:, 0], rays[:, 1])))

    def above_horizon_mask(self, margin_deg: float) -> np.ndarray:
        """``(H, W)`` bool: pixels whose rays rise at least ``margin_deg`` above the plane of
        ``base``. On flat ground they never meet it; the margin covers the vehicle's pitch and
        slopes ahead."""
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        pixels = np.column_stack([u.ravel(), v.ravel()]).astype(np.float64)
        return (self.elevation_deg(pixels) >= margin_deg).reshape(self.height, self.width)

    def _normalised_fov_box(self) -> np.ndarray:
        """``(xmin, xmax, ymin, ymax)``: normalised coordinates that cover the image, with margin."""
        us = np.linspace(-0.5, self.width - 0.5, 65)
        vs = np.linspace(-0.5, self.height - 0.5, 49)
        border = np.vstack([
            np.c_[np.full_like(vs, us[0]), vs], np.c_[np.full_like(vs, us[-1]), vs],
            np.c_[us, np.full_like(us, vs[0])], np.c_[us, np.full_like(us, vs[-1])],
        ])
        n = self.undistort(border)
        lo, hi = n.min(axis=0), n.max(axis=0)
        margin = 0.02 * (hi - lo)
        return np.array([lo[0] - margin[0], hi[0] + margin[0], lo[1] - margin[1], hi[1] + margin[1]])

    def _monotonic_radius(self) -> float:
        """Largest normalised radius below which the radial distortion is still increasing.

        Beyond it plumb-bob folds back and far-off points would land inside the image.
        """
        k1, k2, _, _, k3 = self.dist
        box = self._fov_box
        r_box = float(np.hypot(max(abs(box[0]), abs(box[1])), max(abs(box[2]), abs(box[3]))))
        r = np.linspace(0.0, 2.0 * r_box, 2001)
        r_d = r * (1 + k1 * r**2 + k2 * r**4 + k3 * r**6)
        falling = np.nonzero(np.diff(r_d) <= 0)[0]
        return float(r[falling[0]]) if len(falling) else float("inf")

    def _inside_fov(self, normalised: np.ndarray) -> np.ndarray:
        x, y = normalised[:, 0], normalised[:, 1]
        b = self._fov_box
        return (x >= b[0]) & (x <= b[1]) & (y >= b[2]) & (y <= b[3]) & (np.hypot(x, y) < self._max_radius)

    # -- the ground plane -------------------------------------------------------------------------

    @property
    def homography(self) -> np.ndarray:
        """``(3, 3)`` H = K [r1 r2 t]: ground ``(x, y, 1)`` in base -> undistorted pixels."""
        Rt = np.column_stack([self.R_cam_base[:, 0], self.R_cam_base[:, 1], self.t_cam_base])
        return self.K @ Rt

    @property
    def homography_inv(self) -> np.ndarray:
        """``(3, 3)`` H^-1: undistorted pixels -> ground ``(x, y, 1)`` in base."""
        return np.linalg.inv(self.homography)

    def ground_to_pixels(self, ground_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(N, 2)`` ground points in base -> ``(N, 2)`` distorted pixels and ``(N,)`` valid."""
        xy = np.asarray(ground_xy, dtype=np.float64).reshape(-1, 2)
        return self.project(np.hstack([xy, np.zeros((len(xy), 1))]))

    def pixels_to_ground(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(N, 2)`` distorted pixels -> ``(N, 2)`` ground points in base and ``(N,)`` valid.

        ``valid`` is False for pixels at or above the horizon (their ray never meets the ground
        in front of the camera).
        """
        normalised = self.undistort(pixels)
        h = np.hstack([normalised, np.ones((len(normalised), 1))])
        ground = h @ np.linalg.inv(np.column_stack([self.R_cam_base[:, :2], self.t_cam_base])).T
        w = ground[:, 2]
        safe = np.where(np.abs(w) > 1e-12, w, 1e-12)
        xy = ground[:, :2] / safe[:, None]
        depth = self.to_camera(np.hstack([xy, np.zeros((len(xy), 1))]))[:, 2]
        return xy, (np.abs(w) > 1e-12) & (depth > self.near_m)

    # -- polygons and masks -----------------------------------------------------------------------

    def ground_polygon_to_pixels(self, polygon_base: np.ndarray, step_px: float = 4.0) -> np.ndarray:
        """The visible part of a ground polygon as a ``(K, 2)`` distorted-pixel polygon.

        The polygon (``(M, 2)`` base xy on z = 0) is clipped against the near plane in 3-D, then
        against the image's field of view in normalised coordinates (so no vertex is projected
        from behind the camera or from where distortion folds), its edges are subdivided every
        ``step_px`` pixels so that distorted edges bend as they should, and only then distorted.
        Returns ``(0, 2)`` when nothing of it is in view.
        """
        poly = np.asarray(polygon_base, dtype=np.float64).reshape(-1, 2)
        cam = self.to_camera(np.hstack([poly, np.zeros((len(poly), 1))]))
        cam = clip_polygon(cam, np.array([0.0, 0.0, 1.0]), self.near_m)
        if len(cam) < 3:
            return np.zeros((0, 2))
        n = cam[:, :2] / cam[:, 2:3]
        b = self._fov_box
        for normal, offset in (((1, 0), b[0]), ((-1, 0), -b[1]), ((0, 1), b[2]), ((0, -1), -b[3])):
            n = clip_polygon(n, np.array(normal, dtype=np.float64), offset)
            if len(n) < 3:
                return np.zeros((0, 2))
        if self.has_distortion:
            n = _subdivide(n, step_px / float(self.K[0, 0]))
        return self._distort(n)

    def ground_polygons_to_pixels(self, polygons_base: np.ndarray, step_px: float = 4.0) -> list[np.ndarray]:
        """Batch ``ground_polygon_to_pixels`` for ``(F, M, 2)`` polygons (one per past frame).

        Polygons wholly behind the camera or wholly beyond one side of the field of view are
        dropped, those wholly inside it are distorted in one ``projectPoints`` call, and only the
        ones that straddle an edge go through the clipping path.
        """
        polys = np.asarray(polygons_base, dtype=np.float64)
        n_poly, n_vert = polys.shape[:2]
        cam = self.to_camera(np.concatenate([polys.reshape(-1, 2), np.zeros((n_poly * n_vert, 1))], axis=1))
        cam = cam.reshape(n_poly, n_vert, 3)
        in_front = cam[..., 2] > self.near_m
        n = cam[..., :2] / np.where(in_front, cam[..., 2], 1.0)[..., None]
        b = self._fov_box
        x, y = n[..., 0], n[..., 1]
        inside = in_front & (x >= b[0]) & (x <= b[1]) & (y >= b[2]) & (y <= b[3])
        front_all = in_front.all(axis=1)
        beyond = front_all & ((x < b[0]).all(1) | (x > b[1]).all(1) | (y < b[2]).all(1) | (y > b[3]).all(1))
        out: list[np.ndarray] = [np.zeros((0, 2))] * n_poly
        fast = np.flatnonzero(inside.all(axis=1))
        if len(fast):
            if self.has_distortion:
                step = step_px / float(self.K[0, 0])
                for i in fast:
                    out[i] = self._distort(_subdivide(n[i], step))
            else:
                pixels = n[fast] @ self.K[:2, :2].T + self.K[:2, 2]
                for k, i in enumerate(fast):
                    out[i] = pixels[k]
        slow = np.flatnonzero(~inside.all(axis=1) & ~beyond & in_front.any(axis=1))
        for i in slow:
            out[i] = self.ground_polygon_to_pixels(polys[i], step_px)
        return out

    def fill_ground_polygons(self, mask: np.ndarray, polygons_base: Iterable[np.ndarray], value: int = 1) -> np.ndarray:
        """Rasterise ground polygons (each ``(M, 2)`` in base) into ``mask`` ``(H, W)`` in place."""
        if mask.shape[:2] != (self.height, self.width):
            raise ValueError(f"mask shape {mask.shape[:2]} does not match the {self.width}x{self.height} camera")
        pixel_polys = [self.ground_polygon_to_pixels(p) for p in polygons_base]
        pts = [np.round(p * (1 << _FILL_SHIFT)).astype(np.int32) for p in pixel_polys if len(p) >= 3]
        if pts:
            cv2.fillPoly(mask, pts, value, lineType=cv2.LINE_8, shift=_FILL_SHIFT)
        return mask

    def ground_mask(self, polygons_base: Iterable[np.ndarray]) -> np.ndarray:
        """``(H, W)`` uint8 mask (1 inside) of the visible parts of ground polygons in base."""
        return self.fill_ground_polygons(np.zeros((self.height, self.width), np.uint8), polygons_base)


def _subdivide(polygon: np.ndarray, max_step: float) -> np.ndarray:
    """Insert points along each edge of a closed ``(M, 2)`` polygon so no step exceeds ``max_step``."""
    out = []
    for i in range(len(polygon)):
        a, b = polygon[i], polygon[(i + 1) % len(polygon)]
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / max_step)))
        out.append(a + (b - a) * (np.arange(k)[:, None] / k))
    return np.vstack(out)
