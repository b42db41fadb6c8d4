"""The parts of the rosbag import without a bag: stops and pairing, JointState name matching, tf chaining, image
messages to files."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from fgcal.errors import DatasetError
from fgcal.io.importers.rosbag.images import compressed_image_file, raw_image_file
from fgcal.io.importers.rosbag.joints import match_joint_names, mentions_robot
from fgcal.io.importers.rosbag.stops import StillSettings, find_stops, pair_images, speeds
from fgcal.io.importers.rosbag.tf_chain import TfTree
from fgcal.kinematics.lie import exp_se3, inv_se3

UR = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]


def _schedule(rng, n_stops, rate_hz, jitter_rad):
    """Joint streams with random stop and move durations; (stamps [ns], Q, true stops [(t0, t1)] [ns])."""
    t, stamps, Q, truth = 0.0, [], [], []
    q = rng.uniform(-1, 1, 3)
    for _ in range(n_stops):
        stop, move = rng.uniform(0.6, 2.0), rng.uniform(0.3, 1.5)
        k0 = len(stamps)
        for _ in range(int(stop * rate_hz)):
            stamps.append(t)
            Q.append(q + rng.normal(0, jitter_rad, 3))
            t += 1 / rate_hz
        truth.append((stamps[k0] * 1e9, stamps[-1] * 1e9))
        target = q + rng.uniform(-0.5, 0.5, 3)
        n = int(move * rate_hz)
        for i in range(n):
            stamps.append(t)
            Q.append(q + (target - q) * (1 - np.cos(np.pi * (i + 1) / n)) / 2)
            t += 1 / rate_hz
        q = target
    return (np.array(stamps) * 1e9).astype(np.int64), np.array(Q), truth


@pytest.mark.parametrize("seed", range(5))
def test_stops_are_found_where_the_robot_stood(seed):
    """Encoder jitter of 2e-5 rad at 125 Hz (0.0025 rad/s over one period) stays below the threshold thanks to the
    0.1 s speed window; every stop is found to within that window (the cosine blends start and end slowly)."""
    rng = np.random.default_rng(seed)
    stamps, Q, truth = _schedule(rng, 8, 125.0, 2e-5)
    v = speeds(stamps, lambda i, j: np.abs(Q[i] - Q[j]))
    stops = find_stops(stamps, np.all(v < 0.01, axis=1), 0.5)
    assert len(stops) == len(truth)
    for s, (t0, t1) in zip(stops, truth, strict=True):
        assert abs(s.start_ns - t0) <= 0.11e9 and abs(t1 - s.end_ns) <= 0.11e9


def test_a_gap_in_the_stream_ends_a_stop():
    stamps = (np.r_[np.arange(0, 1.0, 0.02), np.arange(1.6, 2.6, 0.02)] * 1e9).astype(np.int64)
    still = np.ones(len(stamps), bool)
    stops = find_stops(stamps, still, 0.5)                # gap of 0.6 s > dwell / 2
    assert [round(s.duration_s, 2) for s in stops] == [0.98, 0.98]
    assert len(find_stops(stamps, still, 0.5, max_gap_s=1.0)) == 1


def test_images_pair_with_the_stop_they_lie_in():
    stamps = (np.arange(0, 10, 0.05) * 1e9).astype(np.int64)
    still = (stamps < 3e9) | ((stamps > 5e9) & (stamps < 8e9))
    stops = find_stops(stamps, still, 0.5)
    images = (np.array([1.0, 1.51, 2.9, 4.0, 6.0, 6.52, 9.0]) * 1e9).astype(np.int64)
    pairs, inside = pair_images(stops, stamps, images, frames_per_stop=2)
    assert inside.tolist() == [True, True, True, False, True, True, False]
    # per stop the two nearest its middle (1.475 s and 6.475 s), in time order, each with its nearest message
    assert [(p.stop, p.image) for p in pairs] == [(0, 0), (0, 1), (1, 4), (1, 5)]
    assert [round(p.skew_s, 3) for p in pairs] == [0.0, 0.01, 0.0, 0.02]
    assert all(stops[p.stop].first <= p.state <= stops[p.stop].last for p in pairs)


def test_still_settings_are_checked():
    with pytest.raises(DatasetError, match=r"dwell_s must be a finite number > 0, got 0"):
        StillSettings(dwell_s=0)
    with pytest.raises(DatasetError, match=r"frames_per_stop must be an integer >= 1, got 0"):
        StillSettings(frames_per_stop=0)


def test_joint_names_by_name_not_by_position():
    alphabetical = sorted(f"{n}_joint" for n in UR)               # what the UR driver publishes
    idx = match_joint_names(UR, alphabetical, "js")
    assert [alphabetical[i] for i in idx] == [f"{n}_joint" for n in UR]
    prefixed = [f"left_{n}_joint" for n in UR][::-1]
    assert [prefixed[i] for i in match_joint_names(UR, prefixed, "js")] == [f"left_{n}_joint" for n in UR]
    exact = ["joint_a1", "joint_a2"]
    assert match_joint_names(exact, exact[::-1], "js").tolist() == [1, 0]
    explicit = ["j6", "j5", "j4", "j3", "j2", "j1"]
    assert match_joint_names(UR, explicit, "js", explicit=[f"j{k}" for k in range(1, 7)]).tolist() == [5, 4, 3, 2, 1, 0]


def test_joint_name_problems():
    both = [f"left_{n}_joint" for n in UR] + [f"right_{n}_joint" for n in UR]
    with pytest.raises(DatasetError, match=r"js: robot joint 'shoulder_pan' matches several JointState names "
                                           r"\['left_shoulder_pan_joint', 'right_shoulder_pan_joint'\]; give the "
                                           r"names in the robot's order with --joint-names"):
        match_joint_names(UR, both, "js")
    with pytest.raises(DatasetError, match=r"--joint-names gives 2 names, the robot has 6 joints"):
        match_joint_names(UR, UR, "js", explicit=["a", "b"])
    with pytest.raises(DatasetError, match=r"joint\(s\) \['x'\] of --joint-names are not in the JointState message"):
        match_joint_names(UR, UR, "js", explicit=["x"] + UR[1:])
    with pytest.raises(DatasetError, match=r"joint name\(s\) \['elbow'\] appear twice"):
        match_joint_names(UR, UR + ["elbow"], "js")
    assert not mentions_robot(UR, ["finger_joint"]) and mentions_robot(UR, ["finger_joint", "elbow_joint"])


def _random_pose(rng):
    return exp_se3(np.r_[rng.normal(0, 1, 3), rng.normal(0, 0.5, 3)])


def test_tf_chain_through_the_common_ancestor():
    """world -> base (static) and world -> link1 -> link2 -> tool: T_base_tool = inv(T_world_base) T_world_tool
    at every stamp of the moving edges; leading slashes (ROS 1) do not matter."""
    rng = np.random.default_rng(3)
    tree = TfTree("bag")
    A, B = _random_pose(rng), _random_pose(rng)
    tree.add("/world", "base", 0, A, static=True)
    tree.add("link2", "tool", 0, B, static=True)
    stamps = np.arange(5) * 10**8
    L1 = [_random_pose(rng) for _ in stamps]
    L2 = [_random_pose(rng) for _ in stamps]
    for t, a, b in zip(stamps, L1, L2, strict=True):
        tree.add("world", "link1", int(t), a, static=False)
        tree.add("link1", "/link2", int(t) + 10**6, b, static=False)    # 1 ms later, as another publisher would
    got = tree.poses("base", "/tool", max_skew_s=0.005)
    assert got.chain == ("base", "world", "link1", "link2", "tool") and got.dropped_stamps == 0
    want = np.stack([inv_se3(A) @ a @ b @ B for a, b in zip(L1, L2, strict=True)])
    np.testing.assert_allclose(got.T_base_tool, want, atol=1e-12)
    with pytest.raises(DatasetError, match=r"no common stamps within --max-skew 0.0001 s"):
        tree.poses("base", "tool", max_skew_s=1e-4)


def test_tf_problems():
    tree = TfTree("bag")
    tree.add("a", "b", 0, np.eye(4), static=True)
    tree.add("c", "d", 0, np.eye(4), static=False)
    with pytest.raises(DatasetError, match=r"bag: tf frame 'b' has two parents, 'a' and 'c'"):
        tree.add("c", "b", 0, np.eye(4), static=True)
    with pytest.raises(DatasetError, match=r"tf edge 'a' -> 'b' is published on both /tf and /tf_static"):
        tree.add("a", "b", 0, np.eye(4), static=False)
    with pytest.raises(DatasetError, match=r"tf frames 'b' and 'd' are not connected \(roots 'a' and 'c'\)"):
        tree.poses("b", "d", 0.05)
    with pytest.raises(DatasetError, match=r"every tf edge between 'a' and 'b' is static"):
        tree.poses("a", "b", 0.05)


def _msg(pixels, encoding, step=None, big=False):
    data = pixels.astype(pixels.dtype.newbyteorder(">" if big else "<")).tobytes()
    h, w = pixels.shape[:2]
    row = len(data) // h
    if step is not None:                                     # padded rows
        data = b"".join(data[r * row:(r + 1) * row] + b"\0" * (step - row) for r in range(h))
    return SimpleNamespace(encoding=encoding, height=h, width=w, step=step or row, is_bigendian=int(big),
                           data=np.frombuffer(data, np.uint8))


def _decode(f):
    return cv2.imdecode(np.frombuffer(f.data, np.uint8), cv2.IMREAD_UNCHANGED)


def test_raw_encodings_to_png():
    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, (6, 5, 3), dtype=np.uint8)
    np.testing.assert_array_equal(_decode(raw_image_file(_msg(bgr, "bgr8", step=20), "m")), bgr)
    np.testing.assert_array_equal(_decode(raw_image_file(_msg(bgr[:, :, ::-1].copy(), "rgb8"), "m")), bgr)
    bgra = np.dstack([bgr, np.full((6, 5), 255, np.uint8)])
    np.testing.assert_array_equal(_decode(raw_image_file(_msg(bgra, "bgra8"), "m")), bgr)
    g16 = rng.integers(0, 65536, (6, 5), dtype=np.uint16)
    for big in (False, True):
        f = raw_image_file(_msg(g16, "mono16", big=big), "m")
        assert f.suffix == ".png" and (f.width, f.height) == (5, 6)
        np.testing.assert_array_equal(_decode(f), g16)
    bayer = rng.integers(0, 256, (6, 8), dtype=np.uint8)
    assert _decode(raw_image_file(_msg(bayer, "bayer_rggb8"), "m")).shape == (6, 8, 3)


def test_raw_image_problems():
    g = np.zeros((4, 4), np.uint8)
    with pytest.raises(DatasetError, match=r"m: image encoding 'yuv422' is not supported; supported: mono8, 8UC1"):
        raw_image_file(_msg(g, "yuv422"), "m")
    bad = _msg(g, "mono8")
    bad.step = 2
    with pytest.raises(DatasetError, match=r"m: image 4x4 mono8 with step 2 holds 16 bytes: inconsistent"):
        raw_image_file(bad, "m")


def test_compressed_images_are_kept_as_they_are():
    img = np.random.default_rng(1).integers(0, 256, (8, 10), dtype=np.uint8)
    for ext in (".png", ".jpg"):
        data = cv2.imencode(ext, img)[1].tobytes()
        f = compressed_image_file(SimpleNamespace(format="mono8; x compressed", data=np.frombuffer(data, np.uint8)),
                                  "m")
        assert (f.suffix, f.data, f.width, f.height) == (ext, data, 10, 8)
    with pytest.raises(DatasetError, match=r"m: compressed image \(format 'bmp'\) is neither PNG nor JPEG"):
        compressed_image_file(SimpleNamespace(format="bmp", data=np.frombuffer(b"BM1234567", np.uint8)), "m")
    with pytest.raises(DatasetError, match=r"m: compressed PNG image \(format 'png'\) cannot be decoded"):
        compressed_image_file(SimpleNamespace(format="png", data=np.frombuffer(b"\x89PNG\r\n\x1a\nxx", np.uint8)), "m")
    with pytest.raises(DatasetError, match=r"compressedDepth images .* are depth maps"):
        compressed_image_file(SimpleNamespace(format="16UC1; compressedDepth", data=np.zeros(4, np.uint8)), "m")
