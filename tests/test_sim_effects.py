"""Unmodelled effects of the simulation (fgcal.sim.effects): each is in the truth, zero settings change nothing."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

import fgcal
from fgcal.cli.main import main
from fgcal.io.corners_file import read_corners_csv
from fgcal.kinematics.gravity import gravity_torque
from fgcal.kinematics.setup import get_setup
from fgcal.sim.lens import TrueLens, distort_full, fit_camera_model, undistort_full
from fgcal.sim.render import RenderSettings, default_camera, render_board
from fgcal.sim.simulate import SimConfigError, load_sim_config, simulate
from fgcal.sim.variants import effects_from_arguments, make_variants, realistic_effects
from fgcal.testing import assert_jacobian_close, numerical_jacobian
from fgcal.vision.boards import ChessboardSpec
from fgcal.vision.target_map import as_marker_map
from fgcal.vision.targets import marker_corners_local

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "sim"
SMALL = {"seed": 2, "mode": "corners", "n_calibration": 3, "n_validation": 2, "calibration_images": 0}
EXACT = {"pixel_noise_px": 1e-12, "joint_noise_rad": 1e-12}   # (a dataset needs sigmas > 0)
COMPLIANCE = {"rad_per_nm": [0, 1.2e-5, 1.5e-5, 0, 0, 0], "payload": {"mass_kg": 1.0, "com_m": [0, 0, 0.05]}}


def _sim(tmp_path: Path, config: str, name: str = "ds", **overrides) -> Path:
    cfg = load_sim_config(CONFIGS / f"{config}.yaml", {**SMALL, **overrides})
    return simulate(cfg, tmp_path / name)


def _files(folder: Path) -> dict[str, bytes]:
    return {str(f.relative_to(folder)): f.read_bytes() for f in sorted(folder.rglob("*")) if f.is_file()}


def _same_files(a: Path, b: Path) -> bool:
    fa, fb = _files(a), _files(b)
    return fa.keys() == fb.keys() and all(fa[k] == fb[k] for k in fa)


ZERO = {"compliance": {"rad_per_nm": [0.0] * 6, "payload": {"mass_kg": 2.0}},
        "joint_periodic": {"amplitude_rad": [[0.0, 0.0]] * 6}, "joint_backlash_rad": 0.0,
        "lens": {"rational": [0, 0, 0], "thin_prism": [0, 0, 0, 0], "centre_offset_px": [0, 0]},
        "print_scale": 1.0}


@pytest.mark.parametrize("config, extra, overrides", [
    ("paper_ur5_ram", {}, {}),
    ("eye_in_hand_charuco", {"flatness": {"amplitude_m": 0.0}}, {}),
    ("eye_in_hand_charuco", {"tool_pose_jitter": {"sigma_m": 0.0}}, {"samples": "tool_poses"}),
    ("eye_to_hand_charuco", {"flatness": {"shape": "bump", "amplitude_m": 0.0}},
     {"mode": "images", "n_calibration": 1, "n_validation": 1, "render": {"gamma": 1.0, "jpeg_quality": 0}}),
])
def test_zero_settings_give_todays_dataset_byte_for_byte(tmp_path, config, extra, overrides):
    plain = _sim(tmp_path, config, "plain", **overrides)
    zero = _sim(tmp_path, config, "zero", unmodelled={**ZERO, **extra}, **overrides)
    assert _same_files(plain, zero)


def _truth_pixels(ds) -> dict[str, dict[int, np.ndarray]]:
    """Every feature's pixels projected from truth.yaml alone (true robot + joints, hand-eye, markers, lens)."""
    t = ds.truth
    s = get_setup(ds.setup)
    T_ct = s.T_cam_target(t.robot.fk(t.joints), t.transforms[s.base_side], t.transforms[s.tool_side])
    un = t.extra.get("unmodelled", {})
    cam = TrueLens(**un["lens"]["true"]) if "lens" in un else t.camera
    mm = as_marker_map(ds.target)
    scale = un.get("print_scale", 1.0)
    local = mm.points_local if mm.points_local is not None else marker_corners_local(scale * mm.marker_length)
    return {name: {i: cam.project(local @ (T_ct[k] @ T)[:3, :3].T + (T_ct[k] @ T)[:3, 3]) for i, T in t.markers.items()}
            for k, name in enumerate(ds.samples.image)}


def _max_error(folder: Path, pixels: dict) -> float:
    ds = fgcal.load_dataset(folder)
    got = read_corners_csv(folder / "corners.csv", as_marker_map(ds.target).points_per_feature)
    return max(float(np.abs(c - pixels[n][i]).max())
               for n, (ids, cs) in got.items() for i, c in zip(ids, cs, strict=True))


CASES = [
    ("paper_ur5_ram", {"print_scale": 1.02, "compliance": COMPLIANCE, "lens": {"thin_prism": [2e-3, 0, -2e-3, 0]},
                       "joint_periodic": {"amplitude_rad": [[2e-4, 1e-4]] * 6}, "joint_backlash_rad": 4e-4}, {}),
    ("eye_in_hand_charuco", {"print_scale": 1.02, "flatness": {"shape": "bump", "amplitude_m": 0.002},
                             "lens": {"rational": [0.05, -0.1, 0.05], "centre_offset_px": [30, -20]}}, {}),
    ("eye_to_hand_charuco", {"print_scale": 0.98}, {"target": {"type": "charuco", "squares_x": 7, "squares_y": 5,
                            "square_length": 0.04, "marker_length": 0.03, "dictionary": "DICT_5X5_100",
                            "features": "markers"}}),
]


@pytest.mark.parametrize("config, effects, overrides", CASES)
def test_truth_yaml_reproduces_the_corners_and_the_effect_is_in_them(tmp_path, config, effects, overrides):
    ds_dir = _sim(tmp_path, config, "fx", unmodelled=effects, **EXACT, **overrides)
    ds = fgcal.load_dataset(ds_dir)
    assert sorted(ds.truth.extra["unmodelled"]) == sorted(effects)
    assert _max_error(ds_dir, _truth_pixels(ds)) < 1e-5
    # the same seed without the effects: the corners move by far more than the noise
    clean = fgcal.load_dataset(_sim(tmp_path, config, "clean", **EXACT, **overrides))
    assert _max_error(ds_dir, _truth_pixels(clean)) > 0.5


def test_compliance_deflection_equals_the_gravity_model(tmp_path):
    ds = fgcal.load_dataset(_sim(tmp_path, "paper_ur5_ram", unmodelled={"compliance": COMPLIANCE}))
    truth = ds.truth.robot
    assert ds.robot.compliance is None or not np.any(ds.robot.compliance)      # the dataset's model is rigid
    assert ds.robot.mass_model.payload_mass_kg == 1.0                          # ... with the recording's payload
    Q = ds.truth.joints
    expected = np.array(COMPLIANCE["rad_per_nm"]) * gravity_torque(ds.robot.mass_model, Q)
    np.testing.assert_allclose(truth.effective_joints(Q) - Q, expected, rtol=1e-12, atol=1e-15)
    assert np.abs(expected[:, 1]).max() > 1e-4                                 # a real deflection [rad]


def test_periodic_joint_error_and_backlash_are_in_the_true_joints(tmp_path):
    amp = [[2e-4, 1e-4]] * 6
    ds = fgcal.load_dataset(_sim(tmp_path, "paper_ur5_ram", "p", unmodelled={"joint_periodic": {"amplitude_rad": amp}},
                                 **EXACT, repeats=2))
    rec = ds.truth.extra["unmodelled"]["joint_periodic"]
    q = ds.samples.joints
    k = np.arange(1, 3)
    expected = np.sum(np.array(amp) * np.sin(q[..., None] * k + np.array(rec["phase_rad"])), axis=-1)
    np.testing.assert_allclose(ds.truth.joints - q, expected, atol=1e-10)
    # the phases are drawn from the seed: the same seed, the same phases; given phases are used
    again = load_sim_config(CONFIGS / "paper_ur5_ram.yaml",
                            {**SMALL, "unmodelled": {"joint_periodic": {"amplitude_rad": amp}}})
    assert np.array_equal(again.effects.joint_periodic.phase_rad, rec["phase_rad"])
    given = load_sim_config(CONFIGS / "paper_ur5_ram.yaml", {**SMALL, "unmodelled": {"joint_periodic": {
        "amplitude_rad": amp, "phase_rad": [[0.5, 1.0]] * 6}}})
    assert np.array_equal(given.effects.joint_periodic.phase_rad, [[0.5, 1.0]] * 6)
    b = fgcal.load_dataset(_sim(tmp_path, "paper_ur5_ram", "b", unmodelled={"joint_backlash_rad": 4e-4}, **EXACT,
                                repeats=2))
    off = b.truth.joints - b.samples.joints
    np.testing.assert_allclose(np.abs(off), 2e-4, atol=1e-10)
    assert np.array_equal(off[0::2], off[1::2])               # repeated frames of a configuration share it
    assert 0 < np.mean(off > 0) < 1


def test_tool_poses_report_the_rigid_controller_model_plus_jitter(tmp_path):
    kw = {"samples": "tool_poses", "n_calibration": 20, "n_validation": 5}
    plain = fgcal.load_dataset(_sim(tmp_path, "eye_in_hand_charuco", "plain", **kw))
    jit = fgcal.load_dataset(_sim(tmp_path, "eye_in_hand_charuco", "jit", **kw,
                                  unmodelled={"tool_pose_jitter": {"sigma_m": 1e-3, "sigma_rad": 2e-3}}))
    d = jit.samples.T_base_tool[:, :3, 3] - plain.samples.T_base_tool[:, :3, 3]
    assert 0.7e-3 < np.std(d) < 1.3e-3
    assert jit.noise == plain.noise                           # the jitter is not declared
    assert (jit.root / "corners.csv").read_bytes() == (plain.root / "corners.csv").read_bytes()
    comp = fgcal.load_dataset(_sim(tmp_path, "eye_in_hand_charuco", "comp", **kw,
                                   unmodelled={"compliance": COMPLIANCE}))
    np.testing.assert_array_equal(comp.samples.T_base_tool, plain.samples.T_base_tool)   # the controller is rigid
    assert (comp.root / "corners.csv").read_bytes() != (plain.root / "corners.csv").read_bytes()


def test_lens_model_matches_opencv_and_its_jacobian_and_inverse():
    rng = np.random.default_rng(0)
    for _ in range(5):
        dist = np.r_[rng.normal(0, 0.1, 2), rng.normal(0, 1e-3, 2), rng.normal(0, 0.05, 4), rng.normal(0, 2e-3, 4)]
        lens = TrueLens(1280, 720, 950.0, 940.0, 630.0, 365.0, dist, tuple(rng.normal(0, 20, 2)))
        P = np.column_stack([rng.uniform(-0.6, 0.6, 200), rng.uniform(-0.4, 0.4, 200), np.ones(200)])
        xd, yd = lens.distort_normalized(P[:, 0], P[:, 1])
        np.testing.assert_allclose(np.column_stack([950 * xd + 630, 940 * yd + 365]), lens.project(2 * P), atol=1e-9)
        c = np.array(lens.centre_offset_px) / [950.0, 940.0]       # decentred: distortion about the centre c
        np.testing.assert_allclose(np.column_stack(distort_full(P[:, 0] - c[0], P[:, 1] - c[1], lens.dist)) + c,
                                   np.column_stack([xd, yd]), atol=1e-15)
        x, y, _ = lens.undistort_normalized(xd, yd)
        np.testing.assert_allclose(np.column_stack([x, y]), P[:, :2], atol=1e-10)
        x, y, _ = undistort_full(lens.dist, xd - c[0], yd - c[1])
        np.testing.assert_allclose(np.column_stack([x, y]) + c, P[:, :2], atol=1e-10)
        for p in P[:3, :2]:
            _, _, (a, b, c, d) = distort_full(p[0:1], p[1:2], lens.dist, jacobian=True)
            num = numerical_jacobian(lambda v, d=lens.dist: np.r_[distort_full(v[:1], v[1:], d)], p)
            assert_jacobian_close(np.array([[a[0], b[0]], [c[0], d[0]]]), num, atol=1e-8)
    assert np.isnan(lens.project(np.array([[0.0, 0.0, -1.0]]))).all()


def test_lens_declared_camera_fit_or_nominal(tmp_path):
    lens = {"thin_prism": [2e-3, 0, -2e-3, 0], "centre_offset_px": [40, -30], "tangential": [2e-3, 1e-3]}
    fit = fgcal.load_dataset(_sim(tmp_path, "eye_in_hand_charuco", "fit", unmodelled={"lens": lens}))
    nominal = fgcal.load_dataset(_sim(tmp_path, "eye_in_hand_charuco", "nom",
                                      unmodelled={"lens": {**lens, "declared": "nominal"}}))
    cfg = load_sim_config(CONFIGS / "eye_in_hand_charuco.yaml")
    rec = fit.truth.extra["unmodelled"]["lens"]
    assert nominal.camera.to_dict() == cfg.scene.camera.to_dict() != fit.camera.to_dict()
    assert fit.camera.to_dict() == fit.truth.camera.to_dict()
    assert 0.05 < rec["fit_rms_px"] < rec["fit_max_px"] < 10
    again = fit_camera_model(TrueLens(**rec["true"]))
    assert again.camera.to_dict() == fit.camera.to_dict()


def _chessboard_errors(ds_dir: Path) -> tuple[float, float]:
    """RMS [px] of OpenCV's corners in the first image against the truth projection and the declared one."""
    ds = fgcal.load_dataset(ds_dir)
    b = ds.target
    name = ds.samples.image[0]
    img = cv2.imread(str(ds_dir / "images" / name), cv2.IMREAD_GRAYSCALE)
    ok, c = cv2.findChessboardCornersSB(img, (b.squares_x - 1, b.squares_y - 1), flags=cv2.CALIB_CB_ACCURACY)
    assert ok
    c = c.reshape(-1, 2)
    truth = np.array([v[0] for _, v in sorted(_truth_pixels(ds)[name].items())])
    t = ds.truth
    s = get_setup(ds.setup)
    T = s.T_cam_target(t.robot.fk(t.joints[:1]), t.transforms[s.base_side], t.transforms[s.tool_side])[0]
    declared = ds.camera.project(b.corners_board() @ T[:3, :3].T + T[:3, 3])   # the solvers' frame is the board's
    if np.abs(c - truth).mean() > np.abs(c[::-1] - truth).mean():
        c = c[::-1]
    return float(np.sqrt(np.mean((c - truth) ** 2))), float(np.sqrt(np.mean((c - declared) ** 2)))


@pytest.mark.parametrize("effects", [{"print_scale": 1.02}, {"flatness": {"shape": "bump", "amplitude_m": 0.003}},
                                     {"lens": {"thin_prism": [5e-3, 0, -5e-3, 0]}}])
def test_rendered_corners_follow_the_truth_not_the_declared_model(tmp_path, effects):
    ds_dir = _sim(tmp_path, "eye_in_hand_chessboard", mode="images", n_calibration=1, n_validation=0,
                  unmodelled=effects)
    to_truth, to_declared = _chessboard_errors(ds_dir)
    assert to_truth < 0.1 and to_declared > 3 * to_truth + 0.1


def test_camera_response_gamma_and_jpeg():
    cam = default_camera()
    board = ChessboardSpec(9, 6, 0.04)
    T = np.eye(4)
    T[:3, 3] = [-0.16, -0.1, 0.6]
    plain = RenderSettings(noise_sigma=0, illumination=False, blur_sigma_px=0)
    linear, _ = render_board(cam, board, T, 0, plain)
    from dataclasses import replace

    g, _ = render_board(cam, board, T, 0, replace(plain, gamma=2.2))
    expected = np.round(255 * (linear / 255.0) ** (1 / 2.2))
    assert np.abs(g.astype(float) - expected).max() <= 1 and g[0, 0] > linear[0, 0]
    j, _ = render_board(cam, board, T, 0, replace(plain, jpeg_quality=50))
    diff = np.abs(j.astype(float) - linear)
    assert 0 < diff.mean() < 5 and diff.max() > 5          # lossy near the edges, close elsewhere
    with pytest.raises(fgcal.errors.InputError, match="jpeg_quality must be an integer in 0..100"):
        RenderSettings(jpeg_quality=101)


@pytest.mark.parametrize("config, unmodelled, match", [
    ("paper_ur5_ram", {"flatnes": {}}, r"unknown key 'flatnes' \(did you mean 'flatness'\?\)"),
    ("paper_ur5_ram", {"flatness": {"amplitude_m": 1e-3}}, "flatness: applies to board targets"),
    ("paper_ur5_ram", {"tool_pose_jitter": {"sigma_m": 1e-3}}, "applies only with samples: tool_poses"),
    ("paper_ur5_ram", {"compliance": {"rad_per_nm": [1e-5] * 5}}, r"rad_per_nm: expected 6 numbers|shape"),
    ("paper_ur5_ram", {"compliance": {"rad_per_nm": [-1e-5] * 6}}, "must be >= 0"),
    ("paper_ur5_ram", {"joint_periodic": {"amplitude_rad": [1e-4] * 6}}, "amplitude_rad"),
    ("paper_ur5_ram", {"joint_periodic": {"amplitude_rad": [[1e-4]] * 6, "phase_rad": [[0, 1]] * 6}}, "phase_rad"),
    ("paper_ur5_ram", {"lens": {"declared": "fitted"}}, r"declared: expected one of \['fit', 'nominal'\]"),
    ("paper_ur5_ram", {"lens": {"thin_prism": [0.5, 0, 0.5, 0]}}, "folds over"),
    ("paper_ur5_ram", {"print_scale": 3}, r"print_scale: must be in \[0.5, 2.0\]"),
    ("eye_in_hand_charuco", {"flatness": {"shape": "saddle", "amplitude_m": 1e-3}}, "flatness.shape"),
    ("eye_in_hand_charuco", {"flatness": {"shape": "bump"}}, "missing key 'amplitude_m'"),
])
def test_bad_unmodelled_blocks_name_the_key(config, unmodelled, match):
    with pytest.raises(SimConfigError, match=match):
        load_sim_config(CONFIGS / f"{config}.yaml", {"unmodelled": unmodelled})


def test_compliance_needs_a_mass_model(tmp_path):
    robot = tmp_path / "r.yaml"
    text = (CONFIGS.parent / "robots" / "ur5.yaml").read_text()
    robot.write_text(text[:text.index("mass_model:")])
    cfg = (CONFIGS / "paper_ur5_ram.yaml").read_text().replace("../robots/ur5.yaml", str(robot))
    (tmp_path / "c.yaml").write_text(cfg)
    with pytest.raises(SimConfigError, match="no mass_model"):
        load_sim_config(tmp_path / "c.yaml", {"unmodelled": {"compliance": COMPLIANCE}})


def test_make_variants_and_realistic_effects(tmp_path):
    base = CONFIGS / "eye_in_hand_charuco.yaml"
    made = make_variants(base, {"exact": {}, "scale": {"print_scale": 1.01}}, seeds=[0, 1], out_dir=tmp_path / "f",
                         overrides={**SMALL, "seed": 99})
    assert [(v.name, v.seed) for v in made] == [("exact", 0), ("exact", 1), ("scale", 0), ("scale", 1)]
    assert fgcal.load_dataset(made[3].path).truth.extra["unmodelled"] == {"print_scale": 1.01}
    same = simulate(load_sim_config(base, {**SMALL, "seed": 1}), tmp_path / "same")
    assert _same_files(made[1].path, same)
    with pytest.raises(SimConfigError, match="act on rendered images"):
        make_variants(base, {"g": {"gamma": 2.2}}, [0], tmp_path / "g", overrides=SMALL)
    names = {c: set(realistic_effects(load_sim_config(CONFIGS / f"{c}.yaml", ov))) for c, ov in
             (("paper_ur5_ram", {}), ("eye_in_hand_charuco", {"mode": "corners", "samples": "tool_poses"}))}
    assert "flatness" not in names["paper_ur5_ram"] and "camera_response" in names["paper_ur5_ram"]
    assert {"flatness", "tool_pose_jitter", "compliance"} <= names["eye_in_hand_charuco"]
    assert "camera_response" not in names["eye_in_hand_charuco"]


def test_cli_effect_option(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["simulate", str(CONFIGS / "eye_in_hand_charuco.yaml"), "--out", str(out), "--mode", "corners",
                 "--n-calibration", "3", "--n-validation", "1", "--effect", "print_scale=1.005",
                 "--effect", "flatness={shape: bump, amplitude_m: 5.0e-4}"]) == 0
    assert "unmodelled: print_scale, flatness" in capsys.readouterr().out
    assert fgcal.load_dataset(out).truth.extra["unmodelled"]["flatness"] == {"shape": "bump", "amplitude_m": 5e-4}
    assert main(["simulate", str(CONFIGS / "eye_in_hand_charuco.yaml"), "--out", str(tmp_path / "x"),
                 "--effect", "scale=2"]) == 1
    assert "unknown effect(s) ['scale']" in capsys.readouterr().err
    with pytest.raises(SimConfigError, match="expected KEY=VALUE"):
        effects_from_arguments(["print_scale"])


def test_corner_problem_takes_the_joint_effects():
    from fgcal.sim.corners import simulate_corner_problem

    cfg = load_sim_config(CONFIGS / "paper_ur5_ram.yaml", {**SMALL, "unmodelled": {"joint_backlash_rad": 4e-4}})
    rng = np.random.default_rng(0)
    Q = cfg.scene.sample_configurations(4, rng, cfg.q_center, cfg.q_spread, cfg.min_markers)
    p = simulate_corner_problem(cfg.scene, Q, np.ones(4, bool), rng, joint_sigma_rad=1e-9, effects=cfg.effects)
    np.testing.assert_allclose(p.truth["joints"], cfg.effects.true_joints(Q))
    np.testing.assert_allclose(np.abs(p.truth["joints"] - p.joints), 2e-4, atol=1e-7)


def test_points_folded_into_the_image_from_beyond_the_field_of_view_are_not_seen(tmp_path):
    from fgcal.sim.render import unfolded

    cam = load_sim_config(CONFIGS / "eye_in_hand_charuco.yaml").scene.camera      # k2 = -0.19: folds at r > 1
    p = np.array([[0.5, 0.1, 1.0], [1.5, 0.1, 1.0]])
    px = cam.project(p)
    assert np.all((px > 0) & (px < [cam.width, cam.height]))          # both land inside the image ...
    assert unfolded(cam, px, p).tolist() == [True, False]              # ... the second one folded from 56 deg
    lens = TrueLens(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, np.r_[cam.dist, 0.02, -0.05, 0.03])
    assert unfolded(lens, lens.project(p), p).tolist() == [True, False]
    # seed 1 of this cell had 87 such corners (of 3146) before the check
    ds = fgcal.load_dataset(_sim(tmp_path, "eye_in_hand_charuco", seed=1, n_calibration=70, n_validation=30))
    t = ds.truth
    s = get_setup(ds.setup)
    T_ct = s.T_cam_target(t.robot.fk(t.joints), t.transforms[s.base_side], t.transforms[s.tool_side])
    row = {name: k for k, name in enumerate(ds.samples.image)}
    got = read_corners_csv(ds.root / "corners.csv", 1)
    r = [np.hypot(*(T_ct[row[n]] @ t.markers[i])[:2, 3]) / (T_ct[row[n]] @ t.markers[i])[2, 3]
         for n, (ids, _) in got.items() for i in ids]
    assert max(r) < 0.82                                                # the image corner's ray: 0.81


def test_effects_are_deterministic_per_seed(tmp_path):
    fx = {"joint_periodic": {"amplitude_rad": [[1e-4]] * 6}, "joint_backlash_rad": 2e-4, "print_scale": 1.01,
          "flatness": {"shape": "bend_y", "amplitude_m": 1e-3}, "lens": {"thin_prism": [1e-3, 0, 0, 0]}}
    a = _sim(tmp_path, "eye_to_hand_charuco", "a", unmodelled=fx)
    b = _sim(tmp_path, "eye_to_hand_charuco", "b", unmodelled=fx)
    c = _sim(tmp_path, "eye_to_hand_charuco", "c", unmodelled=fx, seed=3)
    assert _same_files(a, b) and not _same_files(a, c)
