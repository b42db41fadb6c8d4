"""The three lens models (fgcal.vision.camera): projection equal to OpenCV's, analytic Jacobians against central
differences, undistortion, camera files and the factors' projection with each model."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fgcal.factors.projection import intrinsics_names, project
from fgcal.io.camera_file import load_camera_file, save_camera_file
from fgcal.testing import assert_jacobian_close, numerical_jacobian
from fgcal.vision.camera import CAMERA_MODELS, FISHEYE, RADTAN, RATIONAL, Camera, distortion, undistort_normalized

#: one camera per model, with strong distortion (a wide-angle lens of each kind)
CAMS = {
    RADTAN: Camera(1280, 720, 950.0, 940.0, 641.0, 359.0, np.array([-0.22, 0.06, 5e-4, -3e-4, -0.01])),
    RATIONAL: Camera(1280, 720, 700.0, 705.0, 642.0, 361.0,
                     np.array([2.0, 0.5, 4e-4, -2e-4, 0.01, 2.3, 1.0, 0.1]), RATIONAL),     # as OpenCV fits wide lenses
    FISHEYE: Camera(1280, 720, 420.0, 421.0, 640.5, 359.5, np.array([0.05, -0.02, 0.004, -0.001]), FISHEYE),
}


def points(rng: np.random.Generator, n: int = 60, half_fov: float = 1.0) -> np.ndarray:
    """Points in front of the camera within ``half_fov`` [rad] of the axis."""
    theta = rng.uniform(0, half_fov, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    d = rng.uniform(0.4, 2.0, n)
    return d[:, None] * np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def opencv_project(cam: Camera, p: np.ndarray) -> np.ndarray:
    if cam.model == FISHEYE:
        out = cv2.fisheye.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.dist)[0]
        return out.reshape(-1, 2)
    return cv2.projectPoints(p, np.zeros(3), np.zeros(3), cam.K, cam.dist)[0].reshape(-1, 2)


@pytest.mark.parametrize("model", CAMERA_MODELS)
def test_projection_equals_opencv(model):
    cam = CAMS[model]
    p = points(np.random.default_rng(0), half_fov=1.1 if model == FISHEYE else 0.55)
    ref = opencv_project(cam, p)
    assert np.abs(cam.project(p) - ref).max() < 1e-8
    assert np.abs(project(p, cam.intrinsics, model=model) - ref).max() < 1e-8
    assert np.abs(cam.project(np.array([[0.0, 0.0, 1.0]])) - [cam.cx, cam.cy]).max() < 1e-12   # the axis


@pytest.mark.parametrize("model", CAMERA_MODELS)
def test_projection_jacobians_numerically(model):
    cam = CAMS[model]
    rng = np.random.default_rng(1)
    P = np.r_[points(rng, 12, 1.1 if model == FISHEYE else 0.55), [[1e-5, -2e-5, 1.0], [0.0, 0.0, 0.7]]]
    intr = cam.intrinsics
    uv, D_p, D_k = project(P, intr, jacobians=True, model=model)
    assert D_k.shape == (len(P), 2, len(intrinsics_names(model)))
    for k in range(len(P)):
        assert_jacobian_close(D_p[k], numerical_jacobian(lambda q, k=k: project(q[None], intr, model=model)[0], P[k]),
                              atol=1e-4, rtol=1e-6, what=f"{model} d uv / d point {k}")
        assert_jacobian_close(D_k[k], numerical_jacobian(lambda i, k=k: project(P[k:k + 1], i, model=model)[0], intr,
                                                         eps=1e-7), atol=1e-4, rtol=1e-6, what=f"{model} d uv / d intr")
    assert_jacobian_close(cam.project_jacobian(P), D_p, atol=1e-12, what="Camera.project_jacobian")


@pytest.mark.parametrize("model", CAMERA_MODELS)
def test_undistortion_inverts_the_model_and_matches_opencv(model):
    cam = CAMS[model]
    p = points(np.random.default_rng(2), half_fov=1.1 if model == FISHEYE else 0.55)
    px = cam.project(p)
    xy, ok = cam.normalized_from_pixels(px)
    assert ok.all()
    assert np.abs(xy - p[:, :2] / p[:, 2:]).max() < 1e-10
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    und = (cv2.fisheye.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist, criteria=crit) if model == FISHEYE
           else cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist, None, None, None, crit)).reshape(-1, 2)
    assert np.abs(xy - und).max() < 1e-6
    # a close start (a neighbour's solution) converges to the same point
    near, ok2 = cam.normalized_from_pixels(px, xy + 1e-3)
    assert ok2.all() and np.abs(near - xy).max() < 1e-10
    back = cam.pixels_from_pinhole(cam.pinhole_from_pixels(px))
    assert np.abs(back - px).max() < 1e-8


def test_fisheye_beyond_ninety_degrees_is_not_ok():
    cam = CAMS[FISHEYE]
    rd = np.array([np.pi / 2 * 1.05 * (1 + 0.05 * (np.pi / 2) ** 2)])   # beyond θ = 90°
    _, _, ok = undistort_normalized(rd, np.zeros(1), cam.dist, FISHEYE)
    assert not ok.any()


def test_fisheye_series_near_the_axis_is_continuous():
    d = CAMS[FISHEYE].dist
    r = np.array([0.9999e-3, 1.0001e-3])
    xd, _, J, C = distortion(r, np.zeros(2), d, FISHEYE)
    assert abs(xd[1] / r[1] - xd[0] / r[0]) < 1e-9 and np.abs(np.diff(J[:, 0, 0])) < 1e-9
    assert np.abs(np.diff(C[:, 0, :], axis=0)).max() < 1e-9


@pytest.mark.parametrize("model", CAMERA_MODELS)
@pytest.mark.parametrize("fmt", ["opencv", "ros"])
def test_camera_files_round_trip_each_model(tmp_path, model, fmt):
    cam = CAMS[model]
    path = save_camera_file(cam, tmp_path / "cam.yaml", fmt)
    text = path.read_text()
    assert f"cols: {cam.lens.n_coefficients}" in text
    if fmt == "ros":
        assert f"distortion_model: {cam.lens.ros_name}" in text
    back = load_camera_file(path)
    assert back.to_dict() == cam.to_dict()


def test_opencv_written_fisheye_and_rational_files(tmp_path):
    """Files as OpenCV writes them: 8 coefficients are the rational model; a fisheye carries fisheye_model: 1."""
    for model, extra in ((RATIONAL, {}), (FISHEYE, {"fisheye_model": 1})):
        cam = CAMS[model]
        fs = cv2.FileStorage(str(tmp_path / f"{model}.yaml"), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", cam.width)
        fs.write("image_height", cam.height)
        for k, v in extra.items():
            fs.write(k, v)
        fs.write("camera_matrix", cam.K)
        fs.write("distortion_coefficients", cam.dist.reshape(-1, 1))
        fs.release()
        assert load_camera_file(tmp_path / f"{model}.yaml").to_dict() == cam.to_dict()


# ---------------------------------------------------------------- intrinsics calibration and the lens CV

def board_observations(cam: Camera, n: int = 14, noise_px: float = 0.1, seed: int = 0):
    """Corner-level board views over the whole field of view of ``cam`` (as ``calibration_coverage: field``)."""
    from fgcal.sim.simulate import calibration_board_poses
    from fgcal.vision.boards import CharucoBoardSpec
    from fgcal.vision.intrinsics import BoardObservations

    board = CharucoBoardSpec.from_dict({"type": "charuco", "squares_x": 7, "squares_y": 5, "square_length": 0.04,
                                        "marker_length": 0.03, "dictionary": "DICT_5X5_100"})
    rng = np.random.default_rng(seed)
    pts = board.corners_board()
    obj, img = [], []
    for T in calibration_board_poses(cam, board, rng, n, "field"):
        obj.append(pts)
        img.append(cam.project(pts @ T[:3, :3].T + T[:3, 3]) + rng.normal(0, noise_px, (len(pts), 2)))
    return BoardObservations(obj, img, list(range(n)), {}, (cam.width, cam.height), "ChArUco")


@pytest.mark.parametrize("model", CAMERA_MODELS)
def test_each_model_calibrates_to_the_corner_noise(model):
    """fit_intrinsics of the right model: RMS at the corner noise (sqrt(2) x 0.1 px per axis), intrinsics within
    a few of their sigmas (fisheye sigmas are fgcal's own, OpenCV's for the others)."""
    from fgcal.vision.intrinsics import fit_intrinsics, intrinsics_sigmas

    cam = CAMS[model]
    obs = board_observations(cam)
    fit = fit_intrinsics(obs.points_board, obs.points_px, obs.size, model)
    assert fit.camera.model == model and len(fit.std_intrinsics) == len(cam.intrinsics)
    assert 0.12 < fit.rms_px < 0.16 and fit.per_image_rms_px.shape == (len(obs.used),)
    err = (fit.camera.intrinsics - cam.intrinsics)[:4] / fit.std_intrinsics[:4]
    assert np.all(np.abs(err) < 5), err
    ours = intrinsics_sigmas(obs.points_board, obs.points_px, fit.camera, fit.T_cam_board)
    np.testing.assert_allclose(ours, fit.std_intrinsics, rtol=1e-3)   # = OpenCV's std where OpenCV gives one


def test_lens_cv_chooses_the_fisheye_and_flags_radtan_on_it():
    from fgcal.solvers.camera.lens_model_selection import select_lens_model

    sel = select_lens_model(board_observations(CAMS[FISHEYE]))
    assert sel.chosen == FISHEYE and sel.misfit(FISHEYE) is None
    i = sel.models.index(RADTAN)
    # per-image held-out residuals of radtan far above the noise level (the fisheye's): the views near the image
    # border, where a fisheye departs most from any polynomial in r
    fisheye = sel.images_px[sel.models.index(FISHEYE)]
    assert fisheye.max() < 0.25 and sel.images_px[i].mean() > 3 * fisheye.mean()
    assert sel.images_px[i].max() > 10 * np.median(fisheye)
    assert "the pinhole-radtan lens model does not fit" in sel.misfit(RADTAN)
    assert sel.to_dict()["chosen"] == FISHEYE
    sel = select_lens_model(board_observations(CAMS[RADTAN]))
    assert sel.chosen == RADTAN and sel.misfit(RADTAN) is None


def test_lens_cv_needs_enough_images():
    from fgcal.solvers.camera.lens_model_selection import select_lens_model

    obs = board_observations(CAMS[RADTAN], n=4)
    with pytest.raises(Exception, match="4 usable calibration images are too few"):
        select_lens_model(obs)


# ---------------------------------------------------------------- rendered calibration images (tiny: 640 x 360)

SMALL = {FISHEYE: Camera(640, 360, 240.0, 240.5, 320.2, 179.8, np.array([0.05, -0.02, 0.004, -0.001]), FISHEYE),
         RATIONAL: Camera(640, 360, 350.0, 352.5, 321.0, 180.5, np.array([2.0, 0.5, 4e-4, -2e-4, 0.01, 2.3, 1.0, 0.1]),
                          RATIONAL)}


def rendered_calibration_dataset(root, cam: Camera, n: int = 12):
    """A dataset folder whose intrinsics come from n rendered ChArUco views over the whole field of ``cam``;
    returns (folder, RMS of the detected corners against the renderer's truth [px, vector])."""
    import yaml

    from fgcal.sim.render import RenderSettings, render_board
    from fgcal.sim.simulate import calibration_board_poses
    from fgcal.vision.boards import CharucoBoardSpec
    from fgcal.vision.intrinsics import observe_board

    board = CharucoBoardSpec.from_dict({"type": "charuco", "squares_x": 6, "squares_y": 4, "square_length": 0.08,
                                        "marker_length": 0.06, "dictionary": "DICT_4X4_50"})
    (root / "calibration").mkdir(parents=True)
    truth = []
    for k, T in enumerate(calibration_board_poses(cam, board, np.random.default_rng(0), n, "field")):
        img, _, info = render_board(cam, board, T, k, RenderSettings(), return_info=True)
        cv2.imwrite(str(root / "calibration" / f"cal{k:02d}.png"), img)
        truth.append(info.board_corners_px)
    obs = observe_board(sorted((root / "calibration").glob("*.png")), board)
    err = np.concatenate([np.linalg.norm(px[:, None] - np.array(list(truth[i].values()))[None], axis=-1).min(axis=1)
                          for i, px in zip(obs.used, obs.points_px, strict=True)])
    board_d = board.to_dict()
    (root / "dataset.yaml").write_text(yaml.safe_dump({"format": "fgcal-dataset/1", "setup": "eye-to-hand",
                                                      "calibration_board": board_d, "target": board_d}))
    (root / "samples.csv").write_text("image,x,y,z,qw,qx,qy,qz\na.png,0,0,0,1,0,0,0\n")
    return root, float(np.sqrt(np.mean(err ** 2)))


def test_fisheye_render_calibrates_at_its_noise_and_radtan_is_refused(tmp_path):
    """Acceptance (issue 19): the fisheye render calibrates to the render's corner noise; pinhole-radtan, the
    default, is refused with the better model named; forced, it is kept with the misfit in the metrics."""
    from fgcal.errors import SolveError
    from fgcal.io.dataset import load_dataset
    from fgcal.solvers.core.inputs import camera_stage

    root, noise_px = rendered_calibration_dataset(tmp_path / "fisheye", SMALL[FISHEYE])
    ds = load_dataset(root)
    with pytest.raises(SolveError, match=r"pinhole-radtan lens model does not fit the calibration images.*"
                                         r"--camera-model fisheye \(or auto\)"):
        camera_stage(ds)
    st = camera_stage(ds, "auto")
    assert st.camera.model == FISHEYE and st.metrics()["camera_model_selection"]["chosen"] == FISHEYE
    assert st.rms_px < 1.2 * noise_px, (st.rms_px, noise_px)
    forced = camera_stage(ds, "pinhole-radtan")
    assert forced.camera.model == RADTAN and "does not fit" in forced.metrics()["camera_model_warning"]
    assert forced.rms_px > 1.5 * st.rms_px


def test_rational_render_calibrates_at_its_noise(tmp_path):
    from fgcal.io.dataset import load_dataset
    from fgcal.solvers.core.inputs import camera_stage

    cam = SMALL[RATIONAL]
    root, noise_px = rendered_calibration_dataset(tmp_path / "rational", cam)
    st = camera_stage(load_dataset(root), "rational")
    assert st.camera.model == RATIONAL and st.rms_px < 1.2 * noise_px, (st.rms_px, noise_px)
    rays = points(np.random.default_rng(5), 200, 0.7)            # the calibrated camera images like the true one
    seen = np.all((cam.project(rays) > 20) & (cam.project(rays) < [cam.width - 20, cam.height - 20]), axis=1)
    assert np.abs(st.camera.project(rays[seen]) - cam.project(rays[seen])).max() < 1.0


def test_fisheye_cell_solves_at_the_corner_noise(tmp_path):
    """Corner-level UR5 cell seen by a fisheye camera (dataset.yaml camera.model: fisheye): the graph, with the
    intrinsics estimated (8 of them), converges and predicts the held-out corners at the simulated noise; the
    result folder keeps the model."""
    import fgcal
    from fgcal.records.result import load_result
    from fgcal.sim.simulate import load_sim_config, simulate
    from tests.conftest import REPO

    cam = {"width": 1280, "height": 720, "fx": 560.0, "fy": 560.0, "cx": 640.0, "cy": 360.0, "model": "fisheye",
           "dist": [0.05, -0.02, 0.004, -0.001]}
    cfg = load_sim_config(REPO / "configs" / "sim" / "paper_ur5_ram.yaml",
                          {"mode": "corners", "n_calibration": 25, "n_validation": 8, "calibration_images": 0,
                           "camera": cam, "pixel_noise_px": 0.2})
    ds = fgcal.load_dataset(simulate(cfg, tmp_path / "fisheye-cell"))
    assert ds.camera.model == FISHEYE
    res = fgcal.solve(ds, "graph", estimate_intrinsics=True, outliers=None, estimate_noise=False,
                      compute_covariance=False)
    assert res.converged and res.camera.model == FISHEYE
    assert [n for n in res.parameter_names if n in ("k1", "k4")] == ["k1", "k4"]
    assert res.validation_reprojection_rms_px < 1.5 * 0.2 * np.sqrt(2)
    res.save(tmp_path / "out")
    assert load_result(tmp_path / "out").camera.to_dict() == res.camera.to_dict()


def test_camera_model_option_with_a_given_camera(tmp_path):
    """A camera given in dataset.yaml keeps its model: another --camera-model is an error naming both; the same
    model (or none) is fine; an unknown one is an error."""
    import yaml

    from fgcal.errors import InputError
    from fgcal.io.dataset import load_dataset
    from fgcal.solvers.core.inputs import camera_stage
    from fgcal.solvers.pipeline import InputOptions

    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump({
        "format": "fgcal-dataset/1", "setup": "eye-to-hand", "camera": SMALL[FISHEYE].to_dict(),
        "target": {"type": "chessboard", "squares_x": 9, "squares_y": 6, "square_length": 0.03}}))
    (tmp_path / "samples.csv").write_text("image,x,y,z,qw,qx,qy,qz\na.png,0,0,0,1,0,0,0\n")
    ds = load_dataset(tmp_path)
    assert camera_stage(ds).camera.model == FISHEYE and camera_stage(ds, FISHEYE).source == "dataset.yaml"
    with pytest.raises(InputError, match=r"the camera is given \(fisheye\); --camera-model rational applies when"):
        camera_stage(ds, RATIONAL)
    with pytest.raises(InputError, match="camera_model must be one of"):
        InputOptions(camera_model="omni")
