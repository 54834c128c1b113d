"""vtdata.labels: kinematic optical flow, F/T contact labels, misaligned partners.

Every expected value below is worked out by hand in the comments (pinhole
camera f = 100 px, principal point (8, 8), 16 x 16 images), never taken from
the function under test.
"""

import math

import numpy as np
import pytest

from vtdata.labels import (
    AlignmentParams,
    ContactParams,
    agreement,
    contact_from_ft,
    contact_next,
    episode_partners,
    flow_from_kinematics,
    misaligned_partners,
    photometric_error,
    warp_backward,
)

# ---------------------------------------------------------------- flow

F, CX, CY, S = 100.0, 8.0, 8.0, 16
K = np.array([[F, 0.0, CX], [0.0, F, CY], [0.0, 0.0, 1.0]])
I4 = np.eye(4)


def trans(x, y, z):
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def rot(axis, angle_deg):
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    t = np.eye(4)
    if axis == "z":
        t[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    elif axis == "y":
        t[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return t


def scene(depth=2.0, rows=slice(4, 8), cols=slice(4, 8)):
    """Plane at `depth` m; body 1 covers rows x cols, the rest is the world (0)."""
    depth0 = np.full((S, S), depth)
    body0 = np.zeros((S, S), dtype=np.int32)
    body0[rows, cols] = 1
    return depth0, body0


def test_translation_parallel_to_the_image_plane():
    # Camera = world. dx = 0.02 m at 2 m: f dx / d = 100 * 0.02 / 2 = 1.0 px to the right.
    depth0, body0 = scene()
    poses0 = np.stack([I4, I4])
    flow, valid = flow_from_kinematics(depth0, body0, poses0, np.stack([I4, trans(0.02, 0, 0)]), K, I4)
    assert flow.dtype == np.float32 and flow.shape == (S, S, 2) and valid.dtype == bool
    assert valid.all()
    expected = np.zeros((S, S, 2))
    expected[4:8, 4:8, 0] = 1.0
    np.testing.assert_allclose(flow, expected, atol=1e-6)
    # +y in the camera frame is up in the image: one row up, dv = -1.0.
    flow, valid = flow_from_kinematics(depth0, body0, poses0, np.stack([I4, trans(0, 0.02, 0)]), K, I4)
    expected = np.zeros((S, S, 2))
    expected[4:8, 4:8, 1] = -1.0
    np.testing.assert_allclose(flow, expected, atol=1e-6)
    assert valid.all()


def test_non_identity_camera():
    # Camera at (1, 0.3, 0.5) looking along world -x: its x (right) is world +y, its y (up)
    # is world +z, its z (backwards) is world +x. A world move of (0, 0.02, 0.04) is a camera
    # move of (0.02, 0.04, 0): at 2 m that is +1 column and -2 rows.
    cam = trans(1.0, 0.3, 0.5)
    cam[:3, :3] = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
    depth0, body0 = scene()
    body0[10:12, 10:12] = 2  # a body that keeps its (non-identity) pose
    b1 = trans(-1.0, 0.3, 0.5) @ rot("z", 30)
    b2 = trans(0.2, -0.1, 0.4) @ rot("y", 45)
    poses0 = np.stack([I4, b1, b2])
    poses1 = np.stack([I4, trans(0, 0.02, 0.04) @ b1, b2])
    flow, valid = flow_from_kinematics(depth0, body0, poses0, poses1, K, cam)
    assert valid.all()
    expected = np.zeros((S, S, 2))
    expected[4:8, 4:8] = (1.0, -2.0)
    np.testing.assert_allclose(flow, expected, atol=1e-6)
    assert np.all(flow[10:12, 10:12] == 0.0)  # exactly: an unchanged pose is not recomputed


def test_translation_along_the_optical_axis_expands_radially():
    # The body comes 1 m closer (2 m -> 1 m): offsets from the principal point double,
    # so the flow equals the offset (u0 - cx, v0 - cy). Pixel (7, 11): (3.5, -0.5);
    # pixel (5, 6): u0 - cx = 6.5 - 8 = -1.5, v0 - cy = 5.5 - 8 = -2.5.
    depth0, body0 = scene(rows=slice(4, 12), cols=slice(4, 12))
    flow, valid = flow_from_kinematics(depth0, body0, np.stack([I4, I4]), np.stack([I4, trans(0, 0, 1.0)]), K, I4)
    assert valid.all()
    np.testing.assert_allclose(flow[7, 11], (3.5, -0.5), atol=1e-6)
    np.testing.assert_allclose(flow[5, 6], (-1.5, -2.5), atol=1e-6)
    np.testing.assert_allclose(flow[4, 4], (4.5 - 8, 4.5 - 8), atol=1e-6)  # the corner pixel
    assert np.all(flow[body0 == 0] == 0.0)


def test_rotation_about_an_axis():
    # Pixel (7, 11) at 2 m sees (x, y, z) = (3.5/100*2, 0.5/100*2, -2) = (0.07, 0.01, -2).
    # The body frame sits at c = (0.03, 0.01, -2); the point is c + (0.04, 0, 0).
    c = trans(0.03, 0.01, -2.0)
    depth0, body0 = scene(rows=slice(6, 9), cols=slice(9, 13))
    # 90 deg about the body's z axis (parallel to the optical axis) through c:
    # (0.04, 0, 0) -> (0, 0.04, 0), the point goes to (0.03, 0.05, -2):
    # u1 = 8 + 100*0.03/2 = 9.5, v1 = 8 - 100*0.05/2 = 5.5; flow = (9.5 - 11.5, 5.5 - 7.5) = (-2, -2).
    flow, valid = flow_from_kinematics(depth0, body0, np.stack([I4, c]), np.stack([I4, c @ rot("z", 90)]), K, I4)
    assert valid[7, 11]
    np.testing.assert_allclose(flow[7, 11], (-2.0, -2.0), atol=1e-6)
    # 90 deg about the body's y axis (vertical): (0.04, 0, 0) -> (0, 0, -0.04): the point goes to
    # (0.03, 0.01, -2.04): u1 = 8 + 3/2.04, v1 = 8 - 1/2.04.
    flow, valid = flow_from_kinematics(depth0, body0, np.stack([I4, c]), np.stack([I4, c @ rot("y", 90)]), K, I4)
    assert valid[7, 11]
    np.testing.assert_allclose(flow[7, 11], (8 + 3 / 2.04 - 11.5, 8 - 1 / 2.04 - 7.5), atol=1e-5)


def test_static_scene_is_exactly_zero_and_valid():
    depth0 = np.full((S, S), 2.0)
    depth0[:4] = 3.0  # sky
    body0 = np.zeros((S, S), dtype=np.int64)
    body0[:4] = -1
    body0[6:9, 6:9] = 1
    body0[10:14, 2:5] = 2
    poses = np.stack([I4, trans(0.1, -0.2, 0.3) @ rot("z", 17), trans(-0.3, 0.1, -1.0) @ rot("y", 33)])
    cam = trans(0.5, -0.4, 1.2) @ rot("y", 20)
    for depth1 in (None, depth0.copy()):
        flow, valid = flow_from_kinematics(depth0, body0, poses, poses.copy(), K, cam, depth1=depth1)
        assert np.all(flow == 0.0)
        assert valid.all()


def test_moving_point_behind_a_nearer_surface_is_masked():
    # Body pixels row 7, cols 4..8 at 2 m move +1 column. At t+1 column 9 of row 7 shows a
    # surface at 1 m: pixel (7, 8) lands there (u1 = 9.5) and is occluded. Column 6 reads
    # 1.997 m, within the 5 mm tolerance: pixel (7, 5) stays valid.
    depth0, body0 = scene(rows=slice(7, 8), cols=slice(4, 9))
    depth1 = np.full((S, S), 2.0)
    depth1[7, 9] = 1.0
    depth1[7, 6] = 1.997
    poses0, poses1 = np.stack([I4, I4]), np.stack([I4, trans(0.02, 0, 0)])
    flow, valid = flow_from_kinematics(depth0, body0, poses0, poses1, K, I4, depth1=depth1)
    expected_valid = np.ones((S, S), dtype=bool)
    expected_valid[7, 8] = False  # moved point occluded
    expected_valid[7, 9] = False  # static background covered at t+1 (depth 2 m behind 1 m)
    np.testing.assert_array_equal(valid, expected_valid)
    np.testing.assert_allclose(flow[7, 4:8, 0], 1.0, atol=1e-6)
    assert np.all(flow[7, 8] == 0.0)
    # Without depth1 there is no occlusion test.
    _, valid = flow_from_kinematics(depth0, body0, poses0, poses1, K, I4)
    assert valid.all()
    # A tighter tolerance (2 mm) masks the 3 mm case too.
    _, valid = flow_from_kinematics(depth0, body0, poses0, poses1, K, I4, depth1=depth1, occlusion_tol=0.002)
    assert not valid[7, 5]


def test_points_leaving_the_image_or_going_behind_the_camera_are_masked():
    # Row 3, cols 10..15 at 2 m, dx = 0.06 m -> +3 px: u1 = c + 3.5, inside only for c <= 12.
    depth0, body0 = scene(rows=slice(3, 4), cols=slice(10, 16))
    flow, valid = flow_from_kinematics(depth0, body0, np.stack([I4, I4]), np.stack([I4, trans(0.06, 0, 0)]), K, I4)
    np.testing.assert_array_equal(valid[3, 10:16], [True, True, True, False, False, False])
    np.testing.assert_allclose(flow[3, 10:13, 0], 3.0, atol=1e-6)
    assert np.all(flow[3, 13:16] == 0.0)
    assert valid.sum() == S * S - 3
    # 3 m towards the camera from 2 m: the points end up 1 m behind it. Near the axis they
    # would project back into the image (mirrored: pixel (7, 7) sees (-0.01, 0.01, -2), moved
    # to (-0.01, 0.01, 1), which a sign-blind projection puts at u = v = 9): still masked.
    depth0, body0 = scene(rows=slice(7, 9), cols=slice(7, 9))
    _, valid = flow_from_kinematics(depth0, body0, np.stack([I4, I4]), np.stack([I4, trans(0, 0, 3.0)]), K, I4)
    assert not valid[7:9, 7:9].any() and valid.sum() == S * S - 4


def test_flow_rejects_bad_inputs():
    depth0, body0 = scene()
    poses = np.stack([I4, I4])
    with pytest.raises(ValueError, match=r"body0 indices must lie in \[-1, 1\]"):
        flow_from_kinematics(depth0, np.full((S, S), 2), poses, poses, K, I4)
    with pytest.raises(ValueError, match="body0 must hold integer"):
        flow_from_kinematics(depth0, body0.astype(float), poses, poses, K, I4)
    with pytest.raises(ValueError, match="intrinsics"):
        flow_from_kinematics(depth0, body0, poses, poses, np.array([[F, 1, CX], [0, F, CY], [0, 0, 1]]), I4)
    with pytest.raises(ValueError, match="poses1 must have shape"):
        flow_from_kinematics(depth0, body0, poses, poses[:1], K, I4)
    with pytest.raises(ValueError, match="occlusion_tol must be >= 0"):
        flow_from_kinematics(depth0, body0, poses, poses, K, I4, depth1=depth0, occlusion_tol=-0.001)


def test_photometric_error_prefers_the_true_flow():
    # I1 is I0 shifted one column right. With flow +1 every pixel finds itself again (the last
    # one lands outside and is left out): error 0. Zero flow: (5 + 10 + 10 + 10) / 4 = 8.75,
    # computed in float (uint8 |0 - 10| would wrap to 246).
    i0 = np.array([[0, 10, 20, 30]], dtype=np.uint8)
    i1 = np.array([[5, 0, 10, 20]], dtype=np.uint8)
    valid = np.ones((1, 4), dtype=bool)
    shift = np.zeros((1, 4, 2), dtype=np.float32)
    shift[..., 0] = 1.0
    assert photometric_error(i0, i1, shift, valid) == 0.0
    assert photometric_error(i0, i1, np.zeros_like(shift), valid) == 8.75
    warped, sampled = warp_backward(i1, shift, valid)
    np.testing.assert_array_equal(warped, [[0, 10, 20, 0]])
    np.testing.assert_array_equal(sampled, [[True, True, True, False]])
    # Only valid pixels count: mask the first two -> zero flow error (10 + 10) / 2.
    assert photometric_error(i0, i1, np.zeros_like(shift), np.array([[False, False, True, True]])) == 10.0
    assert math.isnan(photometric_error(i0, i1, shift, np.zeros((1, 4), dtype=bool)))
    # Fractional flow: pixel c (centre c + 0.5) moved by +0.5 is at c + 1.0, the left edge of
    # pixel c + 1 (pixels are half-open); moved by -0.6 it is at c - 0.1, inside pixel c - 1.
    frac = np.zeros((1, 4, 2), dtype=np.float32)
    frac[0, :, 0] = (0.5, 0.5, -0.6, -0.6)
    warped, sampled = warp_backward(i1, frac, valid)
    np.testing.assert_array_equal(warped, [[0, 10, 0, 10]])
    np.testing.assert_array_equal(sampled, [[True, True, True, True]])
    # The same along rows (channel 1), on the transposed images.
    warped, _ = warp_backward(i1.T, frac[:, :, ::-1].transpose(1, 0, 2), valid.T)
    np.testing.assert_array_equal(warped, [[0], [10], [0], [10]])


def test_kinematic_flow_explains_a_rendered_shift():
    # A textured 4 x 4 body at 2 m in front of a grey wall at 3 m moves +0.02 m in x: one pixel
    # right. Build I1 and depth1 by hand. The wall pixels of column 8 are covered at t+1 and
    # masked by the occlusion test; every other valid pixel finds its colour again.
    rng = np.random.default_rng(0)
    depth0, body0 = scene()
    depth0[body0 == 0] = 3.0
    depth1 = np.full((S, S), 3.0)
    depth1[4:8, 5:9] = 2.0
    i0 = np.full((S, S, 3), 128, dtype=np.uint8)
    i0[4:8, 4:8] = rng.integers(0, 256, size=(4, 4, 3))
    i1 = np.full((S, S, 3), 128, dtype=np.uint8)
    i1[4:8, 5:9] = i0[4:8, 4:8]
    flow, valid = flow_from_kinematics(depth0, body0, np.stack([I4, I4]), np.stack([I4, trans(0.02, 0, 0)]), K, I4,
                                       depth1=depth1)
    np.testing.assert_array_equal(np.argwhere(~valid), [[4, 8], [5, 8], [6, 8], [7, 8]])
    assert photometric_error(i0, i1, flow, valid) == 0.0
    zero_flow_error = np.abs(i1.astype(float) - i0)[valid].mean()  # the body's pixels differ
    assert zero_flow_error > 1.0
    assert photometric_error(i0, i1, np.zeros_like(flow), valid) == pytest.approx(zero_flow_error)


# ---------------------------------------------------------------- contact

def windows(force_z, n_windows):
    """(T, 32, 6) windows whose force is (0, 0, force_z) sample by sample (a (T*32,) stream)."""
    ft = np.zeros((n_windows, 32, 6), dtype=np.float32)
    ft[..., 2] = np.asarray(force_z, dtype=np.float32).reshape(n_windows, 32)
    return ft


def test_noise_alone_never_triggers():
    rng = np.random.default_rng(1)
    ft = rng.normal(0.0, 0.05, size=(300, 32, 6)).astype(np.float32)
    assert not contact_from_ft(ft).any()


def test_step_triggers_after_the_filter_delay():
    # 5 N from global sample 127 = window 3's last sample. Smoothed over 4 samples:
    # 1.25 N at sample 127 (< 2), 2.5 N at sample 128 = window 4's first -> on from window 4.
    stream = np.zeros(8 * 32)
    stream[127:] = 5.0
    expected = np.array([False] * 4 + [True] * 4)
    np.testing.assert_array_equal(contact_from_ft(windows(stream, 8)), expected)
    # Without smoothing the step is seen in window 3 already.
    np.testing.assert_array_equal(contact_from_ft(windows(stream, 8), ContactParams(filter_samples=1)),
                                  [False] * 3 + [True] * 5)
    # The same with sensor noise, the step mid-window 2 (sample 80): on in window 2.
    rng = np.random.default_rng(2)
    stream = np.zeros(8 * 32)
    stream[80:] = 5.0
    ft = windows(stream, 8) + rng.normal(0.0, 0.05, size=(8, 32, 6)).astype(np.float32)
    np.testing.assert_array_equal(contact_from_ft(ft), [False] * 2 + [True] * 6)


def test_hysteresis_holds_between_the_thresholds():
    # w0: 0 N, w1: 5 N, w2-w4: 1.5 N (between off 1 N and on 2 N), w5: 0.5 N, w6: 0 N.
    # In w5 the smoothed force is (3*1.5+0.5)/4 = 1.25, then (2*1.5+2*0.5)/4 = 1.0 (not below 1),
    # then 0.75 -> off at w5's third sample: w5 still counts as contact, w6 does not.
    stream = np.concatenate([np.full(32, v) for v in (0.0, 5.0, 1.5, 1.5, 1.5, 0.5, 0.0)])
    np.testing.assert_array_equal(contact_from_ft(windows(stream, 7)), [False] + [True] * 5 + [False])
    # Rising to 1.5 N only (never above on_force): the state starts off and stays off.
    stream = np.concatenate([np.full(32, v) for v in (0.0, 1.5, 1.5, 1.5)])
    assert not contact_from_ft(windows(stream, 4)).any()


def test_thresholds_are_strict():
    # Exactly on_force (2 N) never switches on; exactly off_force (1 N) after contact keeps it on.
    assert not contact_from_ft(windows(np.full(3 * 32, 2.0), 3)).any()
    stream = np.concatenate([np.full(32, 5.0), np.full(3 * 32, 1.0)])
    assert contact_from_ft(windows(stream, 4)).all()


def test_single_sample_spike_is_rejected():
    stream = np.zeros(4 * 32)
    stream[0] = 3.0  # the very first sample: the samples before the episode count as 0
    stream[40] = 3.0  # 3 N for 1 ms: smoothed 0.75 N
    assert not contact_from_ft(windows(stream, 4)).any()
    np.testing.assert_array_equal(contact_from_ft(windows(stream, 4), ContactParams(filter_samples=1)),
                                  [True, True, False, False])  # unfiltered: both spikes (windows 0, 1) count
    # 3 N held for 3 samples (70..72, window 2) averages 2.25 N > 2 N: a real contact.
    stream = np.zeros(4 * 32)
    stream[70:73] = 3.0
    np.testing.assert_array_equal(contact_from_ft(windows(stream, 4)), [False, False, True, False])


def test_contact_params_are_validated():
    with pytest.raises(ValueError, match="off_force must be < on_force"):
        ContactParams(on_force=1.0, off_force=1.0)
    with pytest.raises(ValueError, match="filter_samples must be an integer >= 1, got 0"):
        ContactParams(filter_samples=0)
    with pytest.raises(ValueError, match="on_force"):
        ContactParams(on_force=float("nan"))
    with pytest.raises(ValueError, match=r"shape \(T, S, 6\)"):
        contact_from_ft(np.zeros((3, 32, 3)))


def test_contact_next_shifts_by_one_frame():
    detected = np.array([False, False, True, False, True])
    np.testing.assert_array_equal(contact_next(detected), [False, True, False, True, True])
    np.testing.assert_array_equal(contact_next(np.array([True, False])), [False, False])
    np.testing.assert_array_equal(contact_next(np.array([True])), [True])
    assert contact_next(np.zeros(0, dtype=bool)).shape == (0,)


def test_agreement_on_a_hand_made_example():
    predicted = np.array([True, True, True, False, False, False, False, False])
    truth = np.array([True, False, False, True, False, False, False, False])
    # tp = 1 (0), fp = 2 (1, 2), fn = 1 (3), tn = 4: accuracy 5/8, precision 1/3, recall 1/2,
    # f1 = 2 * (1/3 * 1/2) / (1/3 + 1/2) = 0.4.
    a = agreement(predicted, truth)
    assert (a["tp"], a["fp"], a["fn"], a["tn"], a["n"]) == (1, 2, 1, 4, 8)
    assert a["accuracy"] == pytest.approx(0.625)
    assert a["precision"] == pytest.approx(1 / 3)
    assert a["recall"] == pytest.approx(0.5)
    assert a["f1"] == pytest.approx(0.4)


def test_agreement_zero_division_cases():
    none = np.zeros(4, dtype=bool)
    a = agreement(none, none)  # both say "never in contact": perfect
    assert (a["accuracy"], a["precision"], a["recall"], a["f1"]) == (1.0, 1.0, 1.0, 1.0)
    a = agreement(none, np.array([True, False, False, False]))  # misses the only contact
    assert (a["accuracy"], a["precision"], a["recall"], a["f1"]) == (0.75, 0.0, 0.0, 0.0)
    a = agreement(np.array([False, True, False, False]), none)  # a false alarm
    assert (a["precision"], a["recall"], a["f1"]) == (0.0, 0.0, 0.0)
    a = agreement(np.zeros(0, dtype=bool), np.zeros(0, dtype=bool))
    assert a["n"] == 0 and a["accuracy"] == 1.0
    with pytest.raises(ValueError, match="same length"):
        agreement(none, np.zeros(3, dtype=bool))


# ---------------------------------------------------------------- alignment

def test_partners_stay_in_their_episode_within_the_shift_range():
    lengths = [50, 3, 25, 1, 12, 0, 40]
    p = AlignmentParams()  # shifts 2..10
    partner, shift = misaligned_partners(lengths, p)
    assert partner.dtype == np.int64 and shift.dtype == np.int64 and partner.shape == (131,)
    starts = np.cumsum([0] + lengths[:-1])
    episode = np.repeat(np.arange(len(lengths)), lengths)
    own = np.arange(partner.size)
    has = partner >= 0
    assert np.all(partner[has] == own[has] + shift[has])
    assert np.all((np.abs(shift[has]) >= 2) & (np.abs(shift[has]) <= 10))
    assert np.all(episode[partner[has]] == episode[has])
    # Without a partner: frame 1 of the 3-frame episode (1 frame either side < 2) and the
    # 1-frame episode. Frames 0 and 2 of the 3-frame episode must pair with each other.
    assert np.all(shift[~has] == 0)
    np.testing.assert_array_equal(np.flatnonzero(~has), [starts[1] + 1, starts[3]])
    np.testing.assert_array_equal(shift[starts[1]:starts[1] + 3], [2, 0, -2])


def test_flips_at_the_episode_ends():
    # |shift| = 3 exactly, length 10: frames 0..2 can only look forward, 7..9 only back.
    partner, shift = episode_partners(10, AlignmentParams(min_shift=3, max_shift=3))
    np.testing.assert_array_equal(shift[:3], [3, 3, 3])
    np.testing.assert_array_equal(shift[7:], [-3, -3, -3])
    assert set(np.abs(shift[3:7])) == {3}
    np.testing.assert_array_equal(partner, np.arange(10) + shift)


def test_largest_fitting_shift_when_neither_direction_fits():
    # Length 9, shifts 8..10: only frames 0 and 8 have a frame >= 8 away, and the only shift
    # that fits is 8 (a drawn 9 or 10 fits neither way and falls back to 8).
    for seed in range(10):
        partner, shift = episode_partners(9, AlignmentParams(min_shift=8, max_shift=10, seed=seed))
        np.testing.assert_array_equal(shift, [8, 0, 0, 0, 0, 0, 0, 0, -8])
        np.testing.assert_array_equal(partner, [8, -1, -1, -1, -1, -1, -1, -1, 0])
    # Length 12, shifts 2..10, frame 5: 5 frames before it, 6 after. Any |shift| <= 5 fits either
    # way; 6 fits forward only; 7..10 fit neither way and fall back to +6, the larger room.
    seen = set()
    for seed in range(60):
        _, shift = episode_partners(12, AlignmentParams(seed=seed))
        seen.add(int(shift[5]))
    assert seen <= {-5, -4, -3, -2, 2, 3, 4, 5, 6}
    assert 6 in seen  # P(|shift| >= 6) = 5/9 per seed: drawn with near certainty
    # Frame 0 of 8-frame episodes, shifts 3..10: 3..7 fit forward, a drawn 8, 9 or 10 falls
    # back to 7, so P(shift = 7) = 4/8 and P(shift = 3) = 1/8. Over 2000 episodes the standard
    # deviations are 0.011 and 0.007.
    _, shift = misaligned_partners([8] * 2000, AlignmentParams(min_shift=3, max_shift=10))
    first = shift[::8]
    assert np.all(first > 0)
    assert abs(np.mean(first == 7) - 0.5) < 0.05
    assert abs(np.mean(first == 3) - 0.125) < 0.04


def test_too_short_episodes_have_no_partner():
    partner, shift = misaligned_partners([2, 1, 0], AlignmentParams(min_shift=2, max_shift=4))
    np.testing.assert_array_equal(partner, [-1, -1, -1])
    np.testing.assert_array_equal(shift, [0, 0, 0])


def test_deterministic_and_seed_dependent():
    lengths = [30, 45, 20]
    a = misaligned_partners(lengths, AlignmentParams(seed=7))
    b = misaligned_partners(lengths, AlignmentParams(seed=7))
    c = misaligned_partners(lengths, AlignmentParams(seed=8))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])


def test_an_episode_does_not_depend_on_the_others():
    p = AlignmentParams(seed=3)
    partner_a, shift_a = misaligned_partners([40, 25], p, episode_indices=[4, 9])
    partner_b, shift_b = misaligned_partners([17, 33, 25], p, episode_indices=[2, 5, 9])
    # Episode 9: global frames 40..64 in the first layout, 50..74 in the second.
    np.testing.assert_array_equal(shift_a[40:], shift_b[50:])
    np.testing.assert_array_equal(partner_a[40:] - 40, partner_b[50:] - 50)
    # Without its index it would be episode 1 and 2 respectively: different draws.
    assert not np.array_equal(misaligned_partners([40, 25], p)[1][40:], misaligned_partners([17, 33, 25], p)[1][50:])


def test_signs_and_magnitudes_are_balanced_over_a_long_episode():
    _, shift = episode_partners(20000, AlignmentParams(seed=11))
    # Binomial(20000, 1/2): standard deviation of the fraction 0.0035; 0.02 is over 5 sigma.
    assert abs(np.mean(shift > 0) - 0.5) < 0.02
    counts = np.bincount(np.abs(shift), minlength=11)[2:]
    assert np.all(np.abs(counts / shift.size - 1 / 9) < 0.01)  # uniform over 2..10


def test_alignment_params_are_validated():
    with pytest.raises(ValueError, match="min_shift=0"):
        AlignmentParams(min_shift=0)
    with pytest.raises(ValueError, match="min_shift=5, max_shift=4"):
        AlignmentParams(min_shift=5, max_shift=4)
    with pytest.raises(ValueError, match="seed must be >= 0"):
        AlignmentParams(seed=-1)
    with pytest.raises(ValueError, match="episode_indices must be distinct"):
        misaligned_partners([5, 5], episode_indices=[1, 1])
    with pytest.raises(ValueError, match="episode_lengths must be >= 0"):
        misaligned_partners([5, -1])


# ---------------------------------------------------------------- partners far enough to tell apart
def test_min_distance_partners_by_hand():
    from vtdata.labels import AlignmentParams, episode_partners

    tips = np.zeros((6, 3))
    tips[3:, 0] = 0.05  # two clusters 5 cm apart
    params = AlignmentParams(min_shift=1, max_shift=2, seed=0, min_distance_mm=30.0)
    partner, shift = episode_partners(6, params, 0, tips=tips)
    assert np.array_equal(partner - np.arange(6), shift)
    assert partner[0] in (3, 4, 5)  # nothing far enough within 2 steps: any far frame
    assert partner[1] in (3,)  # within 2 steps of frame 1, only frame 3 is in the other cluster
    assert partner[2] in (3, 4)
    assert partner[3] in (1, 2)
    assert partner[4] in (2,)
    assert partner[5] in (0, 1, 2)
    # the rule never keeps a close partner; a still episode has none
    still, _ = episode_partners(6, params, 0, tips=np.zeros((6, 3)))
    assert (still == -1).all()


def test_min_distance_off_keeps_the_time_shift_draws():
    from vtdata.labels import AlignmentParams, episode_partners

    a = episode_partners(40, AlignmentParams(2, 10, 7), 3)
    b = episode_partners(40, AlignmentParams(2, 10, 7, min_distance_mm=0.0), 3, tips=np.random.rand(40, 3))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_min_distance_needs_tips_and_a_valid_value():
    from vtdata.labels import AlignmentParams, episode_partners

    with pytest.raises(ValueError, match="tips"):
        episode_partners(5, AlignmentParams(1, 2, 0, min_distance_mm=5.0), 0)
    with pytest.raises(ValueError, match="min_distance_mm"):
        AlignmentParams(min_distance_mm=-1.0)
