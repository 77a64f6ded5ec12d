"""Camera-to-base extrinsics from one checkerboard lying flat on the ground at a known place.

The board's centre ``(x, y)`` in ``base`` and the direction of its rows (``yaw_deg``, the board's
long axis when ``cols > rows``; only its line matters, not which way it points) are measured with
a tape. ``solvePnP`` (IPPE, for planar targets, then Levenberg-Marquardt refinement) gives the
board's pose in the camera; composing it with the board's known pose in ``base`` gives the
camera's. Which end of the board OpenCV numbered first, and which face is up, are not knowable
from the tape: of the four readings, the one that puts the camera above the board with its yaw
closest to ``expected_yaw_deg`` (0: looking forward) wins. A square pattern (``cols == rows``)
is refused because its corner order is ambiguous by 90 degrees.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from calibration.files import R_BODY_OPTICAL, CameraInfo, Extrinsics
from calibration.intrinsics import Checkerboard, detect_corners


@dataclass(frozen=True)
class BoardPlacement:
    """Where the board lies in ``base``: centre ``(x, y)`` (m), row direction ``yaw_deg``, and the
    height of its printed face above the ground (its thickness, m)."""

    x: float
    y: float
    yaw_deg: float = 0.0
    z: float = 0.0


@dataclass(frozen=True)
class ExtrinsicsResult:
    extrinsics: Extrinsics
    rms_px: float
    homography: np.ndarray  # (3, 3) ground (x, y, 1) in base -> undistorted pixels

    @property
    def height_m(self) -> float:
        return self.extrinsics.height_m

    @property
    def roll_deg(self) -> float:
        return float(self.extrinsics.rpy_deg[0])

    @property
    def pitch_deg(self) -> float:
        return float(self.extrinsics.rpy_deg[1])

    @property
    def yaw_deg(self) -> float:
        return float(self.extrinsics.rpy_deg[2])

    def derived(self) -> dict:
        """Informational block for the extrinsics file."""
        return {
            "camera_height_m": self.height_m,
            "roll_deg": self.roll_deg,
            "pitch_deg": self.pitch_deg,
            "yaw_deg": self.yaw_deg,
            "reprojection_rms_px": self.rms_px,
            "ground_homography": [[float(v) for v in row] for row in self.homography],
        }

    def report(self) -> str:
        t = self.extrinsics.translation
        return "\n".join(
            [
                "extrinsics (camera in base)",
                f"  position       x {t[0]:.4f}  y {t[1]:.4f}  z {t[2]:.4f} m",
                f"  camera height  {self.height_m:.4f} m",
                f"  roll pitch yaw {self.roll_deg:.3f} {self.pitch_deg:.3f} {self.yaw_deg:.3f} deg "
                "(pitch > 0: looking down)",
                f"  reprojection RMS {self.rms_px:.3f} px",
                "  ground homography H = K [r1 r2 t]:",
                *(f"    {' '.join(f'{v:12.5f}' for v in row)}" for row in self.homography),
            ]
        )


def _board_in_base(board: Checkerboard, placement: BoardPlacement, flip_order: bool, mirror: bool) -> np.ndarray:
    """``(N, 3)`` base coordinates of the detected corners under one reading of the board."""
    obj = board.object_points().astype(np.float64)[:, :2]
    centred = obj - obj.mean(axis=0)
    if flip_order:  # OpenCV numbered from the other end: a half turn about the centre
        centred = -centred
    if mirror:  # the board's y axis points to the other side of its rows
        centred[:, 1] = -centred[:, 1]
    c, s = np.cos(np.radians(placement.yaw_deg)), np.sin(np.radians(placement.yaw_deg))
    xy = centred @ np.array([[c, s], [-s, c]]) + [placement.x, placement.y]
    return np.c_[xy, np.full(len(xy), placement.z)]


def calibrate_extrinsics(image: np.ndarray, camera_info: CameraInfo, board: Checkerboard,
                         placement: BoardPlacement, *, expected_yaw_deg: float = 0.0,
                         max_rms_px: float = 1.0) -> ExtrinsicsResult:
    """Camera pose in ``base`` from an image of ``board`` lying at ``placement``.

    Raises ``ValueError`` when the board is not found, the pattern is square, no reading puts
    the camera above the ground, or the reprojection RMS exceeds ``max_rms_px``.
    """
    if board.cols == board.rows:
        raise ValueError(f"pattern: a square {board.cols}x{board.rows} pattern is ambiguous by 90 degrees; "
                         "use a board with different inner-corner counts")
    if (image.shape[1], image.shape[0]) != (camera_info.width, camera_info.height):
        raise ValueError(f"image: {image.shape[1]}x{image.shape[0]} does not match the camera_info's "
                         f"{camera_info.width}x{camera_info.height}")
    corners = detect_corners(image, board)
    if corners is None:
        raise ValueError(f"no {board.cols}x{board.rows} checkerboard corners found in the image")
    K, D = camera_info.K, camera_info.D
    best = None
    for flip_order in (False, True):
        for mirror in (False, True):
            points = _board_in_base(board, placement, flip_order, mirror)
            ok, rvec, tvec = cv2.solvePnP(points, corners, K, D, flags=cv2.SOLVEPNP_IPPE)
            if not ok:
                continue
            rvec, tvec = cv2.solvePnPRefineLM(points, corners, K, D, rvec, tvec)
            R_cam_base = cv2.Rodrigues(rvec)[0]
            centre = -R_cam_base.T @ tvec.ravel()
            if centre[2] <= placement.z:
                continue  # camera under the board: the mirrored reading
            projected, _ = cv2.projectPoints(points, rvec, tvec, K, D)
            rms = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - corners) ** 2, axis=1))))
            R_base_body = R_cam_base.T @ R_BODY_OPTICAL.T
            extr = Extrinsics(centre, Rotation.from_matrix(R_base_body))
            yaw_error = abs((extr.rpy_deg[2] - expected_yaw_deg + 180.0) % 360.0 - 180.0)
            if best is None or (yaw_error, rms) < (best[0], best[1]):
                best = (yaw_error, rms, extr, R_cam_base, tvec.ravel())
    if best is None:
        raise ValueError("no reading of the board puts the camera above the ground: check the image and placement")
    _, rms, extr, R_cam_base, t = best
    if rms > max_rms_px:
        raise ValueError(f"extrinsics rejected: reprojection RMS {rms:.3f} px exceeds {max_rms_px} px "
                         "(wrong camera_info or pattern?)")
    H = K @ np.column_stack([R_cam_base[:, 0], R_cam_base[:, 1], t])
    return ExtrinsicsResult(extr, rms, H)
