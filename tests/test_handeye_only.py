"""Hand-eye-only datasets (robot-reported tool poses, no joints): both setups, the split, frame sanity checks.

The datasets are corner level (corners.csv, no images): a flat 3x3 grid of markers seen from varied poses,
with the true corners plus white noise, so every test runs in well under a second per solve.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import fgcal
from fgcal.errors import InputError, SolveError
from fgcal.io.dataset import Samples, write_dataset_files
from fgcal.kinematics.lie import exp_se3, inv_se3, log_so3, make_transform
from fgcal.kinematics.setup import EYE_IN_HAND, EYE_TO_HAND, get_setup
from fgcal.vision.camera import Camera
from fgcal.vision.targets import MarkerMap, marker_map_to_dict

CAMERA = Camera(1280, 720, 950.0, 950.0, 640.0, 360.0, np.zeros(5))
#: base side, tool side of each setup (eye-to-hand: T_base_cam, T_tool_target; eye-in-hand: T_base_target,
#: T_tool_cam)
TRUTH = {"eye-to-hand": (make_transform(np.eye(3), [1.2, 0.1, 0.6]) @ exp_se3(np.r_[0.3, -1.9, 0.2, 0, 0, 0]),
                         exp_se3(np.r_[0.2, -0.1, 0.3, 0.01, 0.02, 0.09])),
         "eye-in-hand": (exp_se3(np.r_[0.1, 0.2, -0.3, 0.7, -0.1, 0.05]),
                         exp_se3(np.r_[0.05, -0.1, 0.2, 0.03, -0.04, 0.08]))}


def grid_target() -> MarkerMap:
    """3x3 markers of 60 mm at 80 mm spacing on a plane (normal +z), marker 4 in the middle is the reference."""
    poses = {3 * r + c: make_transform(np.eye(3), [0.08 * (c - 1), 0.08 * (1 - r), 0.0])
             for r in range(3) for c in range(3)}
    return MarkerMap("DICT_4X4_50", 0.06, poses, reference_marker=4)


def target_views(rng: np.random.Generator, m: int) -> np.ndarray:
    """(m, 4, 4) T_cam_target: the grid 0.45–0.7 m in front of the camera, tilted by up to ~35°."""
    out = []
    for _ in range(m):
        rot = np.r_[rng.uniform(-0.6, 0.6, 2), rng.uniform(-np.pi, np.pi)]
        p = [rng.uniform(-0.08, 0.08), rng.uniform(-0.05, 0.05), rng.uniform(0.45, 0.7)]
        # the markers' +z towards the camera: turn by pi about x, then by rot
        out.append(make_transform(np.eye(3), p) @ exp_se3(np.r_[rot, 0, 0, 0]) @ exp_se3(np.r_[np.pi, 0, 0, 0, 0, 0]))
    return np.stack(out)


def observe(mm, T_ct: np.ndarray, rng: np.random.Generator, sigma_px: float) -> dict[int, np.ndarray]:
    """Marker id -> (4, 2) noisy corners of the markers facing the camera (< 70°)."""
    out = {}
    for i in mm.ids:
        c = mm.corners_target([i])[0] @ T_ct[:3, :3].T + T_ct[:3, 3]
        n = T_ct[:3, :3] @ mm.T_target_marker[i][:3, 2]
        view = -c.mean(axis=0) / np.linalg.norm(c.mean(axis=0))
        px = CAMERA.project(c)
        if n @ view > np.cos(np.radians(70)) and np.all((px > 3) & (px < [CAMERA.width - 4, CAMERA.height - 4])):
            out[i] = px + rng.normal(0, sigma_px, (4, 2))
    return out


def make_dataset(root: Path, setup: str = "eye-in-hand", m: int = 24, seed: int = 0, split: bool = True,
                 poses: str = "T_base_tool", sigma_px: float = 0.2, tool_noise_m: float = 2e-4,
                 yaml_extra: dict | None = None, write_setup: str | None = None,
                 declare_tool_sigma: bool = True) -> tuple[Path, dict]:
    """Write a corner-level hand-eye-only dataset; returns (root, truth by transform name).

    The tool-pose noise it adds (2e-4 rad, ``tool_noise_m``) is declared in dataset.yaml unless
    ``declare_tool_sigma=False`` (then the graph chooses the prior by cross-validation).
    ``poses="T_tool_base"`` writes the inverted tool poses (a frame mistake); ``write_setup`` writes another
    setup into dataset.yaml than the one simulated.
    """
    rng = np.random.default_rng(seed)
    s = get_setup(setup)
    mm = grid_target()
    X_base, X_tool = TRUTH[setup]
    T_ct = target_views(rng, m)
    T_bt = s.T_base_tool(T_ct, X_base, X_tool)
    T_report = T_bt @ exp_se3(np.c_[rng.normal(0, 2e-4, (m, 3)), rng.normal(0, tool_noise_m, (m, 3))])
    if poses == "T_tool_base":
        T_report = inv_se3(T_report)
    rows = ["image,marker_id,corner,u,v"]
    names = [f"img_{k:03d}.png" for k in range(m)]
    for name, T in zip(names, T_ct, strict=True):
        for i, px in sorted(observe(mm, T, rng, sigma_px).items()):
            rows += [f"{name},{i},{c},{px[c, 0]:.6f},{px[c, 1]:.6f}" for c in range(4)]
    root.mkdir(parents=True, exist_ok=True)
    (root / "corners.csv").write_text("\n".join(rows) + "\n")
    n_val = m // 3
    sp = np.array(["calibration"] * (m - n_val) + ["validation"] * n_val) if split else np.array([""] * m)
    samples = Samples(np.array(names), np.arange(m), sp, None, T_report, None, np.arange(m) + 2)
    meta = {"name": "he-only", "setup": write_setup or setup, "camera": CAMERA.to_dict(),
            "target": marker_map_to_dict(mm), "noise": {"pixel_sigma": sigma_px}, **(yaml_extra or {})}
    if declare_tool_sigma:
        meta["noise"] = {**meta["noise"], "tool_sigma_m": max(tool_noise_m, 1e-6), "tool_sigma_rad": 2e-4}
    write_dataset_files(root, meta, samples)
    return root, s.named(X_base, X_tool)


def pose_error(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(position [mm], angle [deg]) between two transforms."""
    return 1e3 * float(np.linalg.norm(A[:3, 3] - B[:3, 3])), float(np.degrees(np.linalg.norm(
        log_so3(A[:3, :3].T @ B[:3, :3]))))


# ---------------------------------------------------------------------------- setups (issue 11, silent wrong)

@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("method", ["staged", "graph"])
def test_setup_is_honoured(tmp_path, setup, method):
    root, truth = make_dataset(tmp_path / "ds", setup)
    res = fgcal.solve(fgcal.load_dataset(root), method)
    assert res.setup.name == setup and res.converged
    assert set(res.transforms) == set(truth)
    for name, T in truth.items():
        dp, da = pose_error(res.transforms[name], T)
        assert dp < 3.0 and da < 0.3, (name, dp, da)
    # the result folder says the setup that was solved
    folder = res.save(tmp_path / "out")
    assert f"setup: {setup}" in (folder / "calibration.yaml").read_text()


def test_public_entry_point(tmp_path):
    root, truth = make_dataset(tmp_path / "ds", "eye-in-hand", m=15)
    res = fgcal.solve_hand_eye(fgcal.load_dataset(root), "staged")
    assert res.setup.name == "eye-in-hand" and set(res.transforms) == set(truth)


@pytest.mark.parametrize("method", ["staged", "graph"])
def test_split_gives_validation_metrics(tmp_path, method):
    root, _ = make_dataset(tmp_path / "ds", "eye-in-hand")
    res = fgcal.solve(fgcal.load_dataset(root), method)
    v = res.validation
    assert res.metrics["n_calibration"] == 16 and res.metrics["n_validation"] == 8
    assert v.n_images == len(v.images) == 8 and v.n is None
    assert 0.2 < v.reprojection_rms_px < 1.2          # corner noise 0.2 px plus the reported poses' noise
    assert v.position_mean_mm < 2.0 and v.orientation_mean_deg < 0.2
    # the validation images did not enter the solve: they are not in the residual table
    assert not set(res.residuals.image) & {f"img_{k:03d}.png" for k in range(16, 24)}


def test_split_seed_resplits(tmp_path):
    root, _ = make_dataset(tmp_path / "ds", "eye-in-hand", split=False)
    ds = fgcal.load_dataset(root)
    a = fgcal.solve(ds, "staged")
    b = fgcal.solve(ds, "staged", split_seed=3)
    assert a.metrics["n_validation"] == b.metrics["n_validation"] == 7     # 30 % of 24
    assert a.metrics["validation"]["images"] != b.metrics["validation"]["images"]


def test_inapplicable_option_is_an_error(tmp_path):
    root, _ = make_dataset(tmp_path / "ds", "eye-in-hand", m=12)
    ds = fgcal.load_dataset(root)
    with pytest.raises(InputError, match=r"estimate_joints=False do not apply to a hand-eye-only dataset"):
        fgcal.solve(ds, "graph", estimate_joints=False)
    with pytest.raises(InputError, match="init"):
        fgcal.solve(ds, "graph", init="nominal")
    # an option at its joint-solve default is still an option the user gave: an error, not tolerated
    with pytest.raises(InputError, match=r"twist_prior_sigma=0.05 do not apply to a hand-eye-only dataset"):
        fgcal.solve(ds, "graph", twist_prior_sigma=0.05)


# ---------------------------------------------------------------------------- frame sanity checks

@pytest.mark.parametrize("method", ["staged", "graph"])
def test_inverted_tool_poses_are_named(tmp_path, method):
    root, _ = make_dataset(tmp_path / "ds", "eye-in-hand", poses="T_tool_base")
    with pytest.raises(SolveError, match=r"look like T_tool_base, not T_base_tool"):
        fgcal.solve(fgcal.load_dataset(root), method)


def test_wrong_setup_is_named(tmp_path):
    # simulated eye-to-hand, declared eye-in-hand: equivalent to inverted poses, and the message says both
    root, _ = make_dataset(tmp_path / "ds", "eye-to-hand", write_setup="eye-in-hand")
    with pytest.raises(SolveError, match=r"setup: eye-to-hand"):
        fgcal.solve(fgcal.load_dataset(root), "staged")


def test_millimetres_are_named(tmp_path):
    root, _ = make_dataset(tmp_path / "ds", "eye-in-hand")
    path = root / "samples.csv"
    lines = path.read_text().splitlines()
    head = lines[0].split(",")
    cols = [head.index(c) for c in ("x", "y", "z")]
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        for c in cols:
            cells[c] = repr(1e3 * float(cells[c]))
        out.append(",".join(cells))
    path.write_text("\n".join(out) + "\n")
    with pytest.raises(SolveError, match=r"millimetres"):
        fgcal.solve(fgcal.load_dataset(root), "staged")


def test_a_poor_consistency_no_frame_fix_explains_is_warned_with_its_code(monkeypatch):
    """6 mm as given, nothing fits clearly better, not hopeless: solved, warned as ``hand_eye_consistency_poor``."""
    from fgcal.records.frame_check import FrameCheck
    from fgcal.solvers.hand_eye import hand_eye_frames as F

    fc = FrameCheck({"as given": {"position_mean_mm": 6.1, "rotation_mean_deg": 0.2},
                     "inverted": {"position_mean_mm": 40.0, "rotation_mean_deg": 3.0}}, "as given", True)
    monkeypatch.setattr(F, "frame_check", lambda *a, **k: fc)
    warnings: list[tuple[str, str]] = []
    assert F.check_frames_or_raise(EYE_IN_HAND, np.eye(4)[None], np.eye(4)[None], "shah", True, warnings) is fc
    assert warnings == [("hand_eye_consistency_poor",
                         "hand-eye consistency is poor (6.1 mm / 0.20 deg) but no frame fix fits better")]


def test_sanity_check_can_be_disabled(tmp_path):
    root, _ = make_dataset(tmp_path / "ds", "eye-in-hand", poses="T_tool_base")
    res = fgcal.solve(fgcal.load_dataset(root), "staged", check_frames=False)
    assert res.metrics["hand_eye_consistency_mean_mm"] > 20       # solved as told, and visibly poor
    assert any("frame check" in w for w in res.warnings) and "frame_check_not_enforced" in res.warnings.codes


def test_good_data_passes_the_check(tmp_path):
    root, _ = make_dataset(tmp_path / "ds", "eye-to-hand")
    res = fgcal.solve(fgcal.load_dataset(root), "staged")
    fc = res.frame_check
    assert fc.best == "as given" and fc.hypotheses["as given"]["position_mean_mm"] < 2.0 and not fc.poor


def test_setup_type_roundtrip():
    assert get_setup("eye-in-hand") is EYE_IN_HAND and get_setup(EYE_TO_HAND) is EYE_TO_HAND
