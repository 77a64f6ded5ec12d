"""FootprintLabeller on synthetic drives with a known camera.

The labeller's masks are checked against independent projections of known ground points (a numpy
pinhole + plumb-bob model written here) to 2 pixels: ground the robot's rectangle covered must
land inside the (2-pixel dilated) mask, ground it never covered outside the (2-pixel eroded) mask.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.ndimage import binary_dilation, binary_erosion

from estimation.state import EventKind, TerrainEvent, VehicleState
from perception.footprint import FootprintConfig, FootprintLabeller, PoseTrack
from perception.geometry import CameraModel
from perception.memory import NON_TRAVERSABLE, TRAVERSABLE

W, H, F = 640, 480, 400.0
CAM_XYZ = (0.3, 0.0, 1.0)
PITCH = 17.0
DIST = (-0.06, 0.01, 0.0, 0.0, 0.0)
BLOCK = 16  # fabricated superpixels: 16x16 blocks
CONFIG = FootprintConfig(length_m=0.8, width_m=0.6, rear_overhang_m=0.15, event_length_m=0.5,
                         min_coverage=0.5, max_distance_m=7.0, horizon_s=10.0, sweep_step_m=0.099, horizon_samples=0)
RECT_X = (-0.15, 0.65)
HALF_W = 0.3
TOL_PX = 2


# ---- the independent reference -------------------------------------------------------------

def _r_base_optical():
    p = math.radians(PITCH)
    body = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    return body @ np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]])


def ref_project(ground_base):
    """(N, 2) ground points in a frame's base -> (N, 2) pixels and (N,) visible."""
    pts = np.c_[ground_base, np.zeros(len(ground_base))] - np.array(CAM_XYZ)
    cam = pts @ _r_base_optical()
    z = cam[:, 2]
    x, y = cam[:, 0] / z, cam[:, 1] / z
    k1, k2 = DIST[0], DIST[1]
    r2 = x * x + y * y
    f = 1 + k1 * r2 + k2 * r2 * r2
    u, v = F * x * f + (W - 1) / 2, F * y * f + (H - 1) / 2
    visible = (z > 0.1) & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
    return np.c_[u, v], visible


def ref_pixel_ground():
    """Ground point (base xy) under each pixel centre, by undistorting with fixed-point iteration."""
    v, u = np.mgrid[0:H, 0:W].astype(float)
    xd, yd = (u - (W - 1) / 2) / F, (v - (H - 1) / 2) / F
    x, y = xd.copy(), yd.copy()
    for _ in range(20):
        r2 = x * x + y * y
        f = 1 + DIST[0] * r2 + DIST[1] * r2 * r2
        x, y = xd / f, yd / f
    rays = np.stack([x, y, np.ones_like(x)], -1) @ _r_base_optical().T
    down = rays[..., 2] < -1e-6
    lam = np.where(down, -CAM_XYZ[2] / np.where(down, rays[..., 2], -1.0), 0.0)
    return np.array(CAM_XYZ[:2]) + lam[..., None] * rays[..., :2], down


def to_base(points_world, pose):
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points_world) - [x, y]
    return np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]]


def in_rect(points_world, pose, x_range=RECT_X, half_w=HALF_W):
    b = to_base(points_world, pose)
    return (b[:, 0] >= x_range[0]) & (b[:, 0] <= x_range[1]) & (np.abs(b[:, 1]) <= half_w)


def swept(points_world, poses, **kw):
    hit = np.zeros(len(points_world), bool)
    for pose in poses:
        hit |= in_rect(points_world, pose, **kw)
    return hit


def check_mask_against_points(mask, frame_pose, inside_world, outside_world):
    """Visible inside points land in the dilated mask, visible outside points off the eroded one."""
    k = np.ones((3, 3), bool)
    grown = binary_dilation(mask.astype(bool), k, iterations=TOL_PX)
    shrunk = binary_erosion(mask.astype(bool), k, iterations=TOL_PX)
    counts = []
    for pts, image, want in ((inside_world, grown, True), (outside_world, shrunk, False)):
        px, vis = ref_project(to_base(pts, frame_pose))
        ij = np.round(px[vis]).astype(int)
        hits = image[ij[:, 1], ij[:, 0]]
        assert np.all(hits == want), (
            f"{np.sum(hits != want)} of {len(hits)} {'inside' if want else 'outside'} points misplaced"
        )
        counts.append(int(vis.sum()))
    return counts


# ---- fixtures: camera, fabricated superpixels, drives ------------------------------------------

@pytest.fixture(scope="module")
def camera():
    return CameraModel.from_params(W, H, F, dist=DIST, translation=CAM_XYZ, rpy_deg=(0.0, PITCH, 0.0))


def block_segments():
    v, u = np.mgrid[0:H, 0:W]
    seg = (v // BLOCK) * (W // BLOCK) + u // BLOCK
    ids = np.arange(seg.max() + 1)
    features = np.c_[ids, ids // (W // BLOCK), ids % (W // BLOCK)].astype(np.float32)
    return seg.astype(np.int32), features


def straight(t):
    return (t, 0.0, 0.0)


def arc(t, radius=3.0):
    th = t / radius
    return (radius * math.sin(th), radius * (1 - math.cos(th)), th)


def drive(labeller, path, t_end, frame_times, events=(), rate_hz=50.0):
    """Feed poses at rate_hz and frames/events at their times, in time order; returns samples."""
    seg, feats = block_segments()
    samples = []
    frames = sorted(frame_times)
    events = sorted(events, key=lambda e: e[0])
    fid = 0
    for i in range(int(round(t_end * rate_hz)) + 1):
        t = i / rate_hz
        while frames and frames[0] <= t:
            labeller.add_frame(fid, frames.pop(0), seg, feats)
            fid += 1
        x, y, yaw = path(t)
        samples += labeller.add_state(VehicleState(t=t, x=x, y=y, yaw=yaw, speed=1.0))
        while events and events[0][0] <= t:
            samples += labeller.add_event(events.pop(0)[1])
    return samples


def ground_grid(x0, x1, y0, y1, step=0.02):
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.c_[xs.ravel(), ys.ravel()]


# ---- tests ------------------------------------------------------------------------------------

def test_straight_drive_footprint_lands_on_the_right_pixels_and_superpixels(camera):
    lab = FootprintLabeller(camera, CONFIG)
    samples = drive(lab, straight, 4.0, [0.005, 1.005])
    assert lab.frame_ids == [0, 1]
    grid = ground_grid(-1.0, 7.0, -2.0, 2.0)
    inside = grid[(np.abs(grid[:, 1]) <= HALF_W) & (grid[:, 0] <= 4.0 + RECT_X[1])]
    outside = grid[(np.abs(grid[:, 1]) >= HALF_W) | (grid[:, 0] >= 4.0 + RECT_X[1])]
    ground, down = ref_pixel_ground()
    seg, _ = block_segments()
    for fid, t_frame in ((0, 0.005), (1, 1.005)):
        pose = lab.frame_pose(fid)
        np.testing.assert_allclose(pose, straight(t_frame), atol=1e-9)
        mask = lab.mask(fid, TRAVERSABLE)
        n_in, n_out = check_mask_against_points(mask, pose, inside, outside)
        assert n_in > 1000 and n_out > 1000
        # superpixels: reference coverage from per-pixel ground points
        g = ground.reshape(-1, 2) + [pose[0], 0.0]
        covered = (down.ravel() & (np.abs(g[:, 1]) <= HALF_W) & (g[:, 0] <= 4.0 + RECT_X[1]))
        coverage = np.bincount(seg.ravel(), covered, minlength=seg.max() + 1) / BLOCK**2
        got = {s.segment for s in samples if s.frame_id == fid}
        must, never = set(np.flatnonzero(coverage >= 0.6)), set(np.flatnonzero(coverage <= 0.4))
        assert len(must) > 50
        assert must <= got and not (got & never)
    for s in samples:
        assert s.label == TRAVERSABLE and s.t in (0.005, 1.005)
        assert s.feature[0] == s.segment  # the feature row of that superpixel
    keys = [(s.frame_id, s.segment) for s in samples]
    assert len(keys) == len(set(keys))  # one sample per (frame, superpixel)


def test_curved_drive_footprint_lands_on_the_right_pixels(camera):
    lab = FootprintLabeller(camera, CONFIG)
    t_end = 4.5
    drive(lab, arc, t_end, [0.005, 1.505])
    grid = ground_grid(-1.0, 4.5, -1.5, 4.5)
    dense = lambda t0, t1: [arc(t) for t in np.arange(t0, t1 + 1e-9, 0.02)]
    ever = swept(grid, dense(0.0, t_end))
    for fid, t_frame in ((0, 0.005), (1, 1.505)):
        pose = lab.frame_pose(fid)
        np.testing.assert_allclose(pose, arc(t_frame), atol=1e-4)  # linear interpolation on an arc
        later = swept(grid, dense(t_frame + 0.15, t_end - 0.15))
        mask = lab.mask(fid, TRAVERSABLE)
        n_in, n_out = check_mask_against_points(mask, pose, grid[later], grid[~ever])
        assert n_in > 300 and n_out > 1000
    # the second frame looks along the tangent; the arc leaves the image on its left side
    left_col = lab.mask(1)[:, :3].any()
    assert left_col


def test_ground_driven_behind_the_camera_labels_nothing(camera):
    def out_and_back(t):  # 1 m forward, then 3 m in reverse
        return ((t if t <= 1.0 else 2.0 - t), 0.0, 0.0)

    lab = FootprintLabeller(camera, CONFIG)
    samples = drive(lab, out_and_back, 4.0, [1.0])
    assert lab.frame_ids == [0]
    assert lab.mask(0).sum() == 0 and not samples


def test_far_sideways_drive_outside_the_image_labels_nothing(camera):
    lab = FootprintLabeller(camera, CONFIG)
    seg, feats = block_segments()
    lab.add_state(VehicleState(t=0.0, x=0.0, y=0.0, yaw=0.0, speed=0.0))
    lab.add_frame(0, 0.0, seg, feats)
    samples = []
    for i in range(1, 201):  # a jump to a lane 8 m to the left, then 4 m along it
        samples += lab.add_state(VehicleState(t=1 + i * 0.02, x=i * 0.02, y=8.0, yaw=0.0, speed=1.0))
    assert lab.frame_pose(0) == (0.0, 0.0, 0.0)
    assert lab.mask(0).sum() == 0 and not samples


def test_bumper_event_marks_the_zone_ahead_in_earlier_frames_only(camera):
    lab = FootprintLabeller(camera, CONFIG)
    bump = TerrainEvent(t=2.0, kind=EventKind.BUMPER, state=VehicleState(t=2.0, x=2.0, y=0.0, yaw=0.0, speed=1.0))
    samples = drive(lab, straight, 2.6, [0.005, 1.005, 2.5], events=[(2.02, bump)])
    bad = [s for s in samples if s.label == NON_TRAVERSABLE]
    assert bad and {s.frame_id for s in bad} == {0, 1}
    grid = ground_grid(0.0, 6.0, -2.0, 2.0)
    zone_x = (2.0 + RECT_X[1], 2.0 + RECT_X[1] + 0.5)
    in_zone = (grid[:, 0] >= zone_x[0]) & (grid[:, 0] <= zone_x[1]) & (np.abs(grid[:, 1]) <= HALF_W)
    for fid in (0, 1):
        mask = lab.mask(fid, NON_TRAVERSABLE)
        n_in, n_out = check_mask_against_points(mask, lab.frame_pose(fid), grid[in_zone], grid[~in_zone])
        assert n_in > 200
    assert lab.mask(2, NON_TRAVERSABLE).sum() == 0


def test_slip_event_labels_frames_before_the_spell_started(camera):
    lab = FootprintLabeller(camera, CONFIG)
    start = VehicleState(t=1.5, x=1.5, y=0.0, yaw=0.0, speed=1.0)
    slip = TerrainEvent(t=1.5, kind=EventKind.SLIP, state=start, t_detected=2.5)
    samples = drive(lab, straight, 2.6, [0.005, 1.005, 2.005], events=[(2.5, slip)])
    bad = {s.frame_id for s in samples if s.label == NON_TRAVERSABLE}
    assert bad == {0, 1}  # frame 2 came after the slip began: it cannot have seen the ground ahead
    assert lab.mask(2, NON_TRAVERSABLE).sum() == 0


def test_frame_pose_is_interpolated_and_history_is_bounded(camera):
    cfg = FootprintConfig(max_frames=3, horizon_s=2.0)
    lab = FootprintLabeller(camera, cfg)
    seg, feats = block_segments()
    lab.add_frame(0, 0.5, seg, feats)  # before any pose: resolved when a later pose arrives
    lab.add_state(VehicleState(t=0.4, x=0.0, y=0.0, yaw=math.pi - 0.1, speed=1.0))
    assert lab.frame_pose(0) is None
    lab.add_state(VehicleState(t=0.6, x=2.0, y=-1.0, yaw=-math.pi + 0.1, speed=1.0))
    x, y, yaw = lab.frame_pose(0)
    assert (x, y) == pytest.approx((1.0, -0.5))
    assert math.cos(yaw) == pytest.approx(-1.0)  # through +-pi, not through 0
    for i in range(1, 6):
        lab.add_frame(i, 0.6 + 0.1 * i, seg, feats)
    assert lab.frame_ids == [3, 4, 5]  # max_frames
    lab.add_state(VehicleState(t=2.95, x=2.0, y=-1.0, yaw=0.0, speed=0.0))
    assert lab.frame_ids == [4, 5]  # horizon: the 0.9 s frame is more than 2 s old
    lab.add_state(VehicleState(t=3.05, x=2.0, y=-1.0, yaw=0.0, speed=0.0))
    assert lab.frame_ids == [5]


def test_pose_track_refuses_gaps_and_backwards_time():
    track = PoseTrack(keep_s=5.0)
    track.append(0.0, 0.0, 0.0, 0.0)
    track.append(1.0, 1.0, 0.0, 0.0)
    assert track.interpolate(0.25, max_gap_s=2.0) == pytest.approx((0.25, 0.0, 0.0))
    assert track.interpolate(0.25, max_gap_s=0.5) is None
    assert track.interpolate(1.5, max_gap_s=2.0) is None
    with pytest.raises(ValueError, match="backwards"):
        track.append(0.5, 0.0, 0.0, 0.0)


def test_bad_frames_are_refused(camera):
    lab = FootprintLabeller(camera, CONFIG)
    seg, feats = block_segments()
    with pytest.raises(ValueError, match="shape"):
        lab.add_frame(0, 0.0, seg[:100], feats)
    with pytest.raises(ValueError, match="ids must lie"):
        lab.add_frame(0, 0.0, seg, feats[:10])
    with pytest.raises(ValueError, match="integer"):
        lab.add_frame(0, 0.0, seg.astype(float), feats)
    lab.add_frame(0, 1.0, seg, feats)
    with pytest.raises(ValueError, match="older"):
        lab.add_frame(1, 0.5, seg, feats)
    assert lab.frame_ids == [0]
    with pytest.raises(ValueError, match="min_coverage"):
        FootprintConfig(min_coverage=0.0)


def test_frames_within_the_minimum_interval_are_not_kept(camera):
    import dataclasses

    lab = FootprintLabeller(camera, dataclasses.replace(CONFIG, min_frame_interval_s=0.2))
    seg, feats = block_segments()
    kept = [lab.add_frame(i, 0.1 * i, seg, feats) for i in range(7)]  # a 10 Hz camera
    assert kept == [True, False, True, False, True, False, True]
    assert lab.frame_ids == [0, 2, 4, 6]
    with pytest.raises(ValueError, match="min_frame_interval_s"):
        FootprintConfig(min_frame_interval_s=-1.0)


def test_above_horizon_samples_come_only_from_superpixels_over_the_horizon(camera):
    from dataclasses import replace

    seg, feats = block_segments()
    above = camera.above_horizon_mask(5.0)
    share = np.bincount(seg.ravel(), weights=above.ravel(), minlength=len(feats)) / np.bincount(seg.ravel())
    expected = set(np.flatnonzero(share >= 0.5).tolist())
    assert 0 < len(expected) < len(feats) // 2

    def labelled(n, frame_id=3):
        lab = FootprintLabeller(camera, replace(CONFIG, horizon_samples=n, horizon_margin_deg=5.0))
        assert lab.add_frame(frame_id, 1.0, seg, feats)
        return lab.label_above_horizon(frame_id)

    got = labelled(7)
    assert len(got) == 7 and {s.segment for s in got} <= expected
    assert all(s.label == NON_TRAVERSABLE and s.frame_id == 3 and s.t == 1.0 for s in got)
    for s in got:
        np.testing.assert_array_equal(s.feature, feats[s.segment])
    assert [s.segment for s in labelled(7)] == [s.segment for s in got]  # deterministic
    assert {s.segment for s in labelled(1000)} == expected  # all of them when fewer than asked (1000: the range's top)
    off = FootprintLabeller(camera, CONFIG)
    off.add_frame(0, 0.0, seg, feats)
    assert off.label_above_horizon(0) == []
    with pytest.raises(KeyError):
        off.label_above_horizon(99)
    held = off.frame_segments(0)  # the segments kept for the frame, not writable from outside
    np.testing.assert_array_equal(held, seg)
    with pytest.raises(ValueError):
        held[0, 0] = 1
    with pytest.raises(KeyError):
        off.frame_segments(99)
    with pytest.raises(ValueError, match="horizon_samples"):
        FootprintConfig(horizon_samples=-1)
    with pytest.raises(ValueError, match="horizon_margin_deg"):
        FootprintConfig(horizon_margin_deg=90.0)


def test_a_frame_older_than_the_history_behind_the_latest_pose_is_not_kept(camera):
    lab = FootprintLabeller(camera, FootprintConfig(horizon_s=2.0))
    seg, feats = block_segments()
    lab.add_state(VehicleState(t=10.0, x=0.0, y=0.0, yaw=0.0, speed=1.0))
    assert lab.add_frame(0, 7.5, seg, feats) is False  # 2.5 s behind the poses: a pipeline running late
    assert lab.frame_ids == []
    assert lab.add_frame(1, 8.5, seg, feats) is True
    assert lab.frame_ids == [1]
    assert lab.label_above_horizon(1) is not None


def test_the_history_keeps_label_maps_in_the_smallest_type_that_holds_their_ids(camera):
    seg, feats = block_segments()
    lab = FootprintLabeller(camera, CONFIG)
    lab.add_frame(0, 0.0, seg, feats)
    small = lab.frame_segments(0)
    assert small.dtype == np.int16 and np.array_equal(small, seg)
    many = (np.arange(H * W).reshape(H, W) % 40_000).astype(np.int32)  # ids past int16's range
    lab.add_frame(1, 1.0, many, np.zeros((40_000, 3), np.float32))
    big = lab.frame_segments(1)
    assert big.dtype == np.int32 and np.array_equal(big, many)
    seg[0, 0] = 7  # the caller's buffer reused: the history holds its own copy
    assert small[0, 0] == 0
