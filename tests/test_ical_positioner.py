"""ROS-Industrial's 2-axis positioner: robot file FK against the source's DH formula, the importer (frames,
split, bad input), and graph / staged solves on synthetic and on the real (shared) data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

import fgcal
from fgcal.cli.main import main
from fgcal.errors import DatasetError
from fgcal.io.importers.ical_positioner import (
    SOURCE_BASE_OFFSET,
    blocked_validation,
    import_ical_positioner,
    load_ical_positioner,
    sweeps,
)
from fgcal.kinematics.lie import inv_se3
from fgcal.solvers.tracker.tracker import evaluate, fit_frames

REPO = Path(__file__).resolve().parents[1]
ROBOT = REPO / "configs" / "robots" / "ical_positioner_2axis.yaml"
SRC = REPO.parent / "shared" / "datasets" / "ical-charuco-static" / "kinematic_calibration"
#: the source's DH rows [d, theta, r, alpha] (examples/kinematic_calibration.cpp, createTwoAxisPositioner)
NOMINAL_DH = np.array([[0.0, 0.0, 0.0, -np.pi / 2], [-0.475, -np.pi / 2, 0.0, 0.0]])
GUESSES = {"camera_mount_to_camera_guess": {"x": 2.2, "y": 0.7, "z": 1.075, "qw": 1.0, "qx": 0.0, "qy": 0.0,
                                            "qz": 0.0},
           "target_mount_to_target_guess": {"x": 0.17, "y": -0.65, "z": 0.5, "qw": 0.547419, "qx": 0.447585,
                                            "qy": -0.547419, "qz": -0.447585}}


def _source_fk(dh: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The source's chain written out: each link Trans_z(d) Rot_z(theta + q) Trans_x(r) Rot_x(alpha)."""
    def trans(axis: int, x: float) -> np.ndarray:
        T = np.eye(4)
        T[axis, 3] = x
        return T

    def rot(axis: str, a: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler(axis, a).as_matrix()
        return T

    T = np.eye(4)
    for (d, theta, r, alpha), qi in zip(dh, q, strict=True):
        T = T @ trans(2, d) @ rot("z", theta + qi) @ trans(0, r) @ rot("x", alpha)
    return T


def _pose_entry(T: np.ndarray) -> dict:
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return {"x": float(T[0, 3]), "y": float(T[1, 3]), "z": float(T[2, 3]), "qw": float(w), "qx": float(x),
            "qy": float(y), "qz": float(z)}


def _pose_matrix(p: dict) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([p["qx"], p["qy"], p["qz"], p["qw"]]).as_matrix()
    T[:3, 3] = [p["x"], p["y"], p["z"]]
    return T


def _write_source(folder: Path, Q: np.ndarray, T_cam_target: np.ndarray, guesses: dict = GUESSES) -> Path:
    """A source folder as the ROS-Industrial example lays it out (keys: increasing timestamps)."""
    folder.mkdir(parents=True, exist_ok=True)
    data = {str(1593701755 + 40 * i): {"camera_joints": [], "pose": _pose_entry(T),
                                       "target_joints": [float(x) for x in q]}
            for i, (q, T) in enumerate(zip(Q, T_cam_target, strict=True))}
    (folder / "measurements.yaml").write_text(yaml.safe_dump(data))
    (folder / "pose_initial_guesses.yaml").write_text(yaml.safe_dump(guesses))
    return folder


def _sweep_joints(n_sweeps: int = 7, n_per: int = 12) -> np.ndarray:
    """Joint 2 turning through a revolution at each of ``n_sweeps`` joint-1 settings within ±30°, as recorded."""
    q1 = np.radians(np.linspace(-30, 30, n_sweeps))
    q2 = np.arange(n_per) * 2 * np.pi / n_per
    return np.array([[a, b] for a in q1 for b in q2])


def _synthetic(tmp_path: Path, dh: np.ndarray, noise_m: float = 1e-4, noise_rad: float = 1e-4, seed: int = 0
               ) -> tuple[Path, np.ndarray, np.ndarray]:
    """A source folder simulated with the DH rows ``dh`` and frames a few cm / degrees from the guesses."""
    rng = np.random.default_rng(seed)
    T_mount_cam = _pose_matrix(GUESSES["camera_mount_to_camera_guess"])
    T_mount_cam[:3, :3] = Rotation.from_rotvec([0.02, -0.03, 0.01]).as_matrix() @ T_mount_cam[:3, :3]
    T_mount_cam[:3, 3] += [0.03, -0.02, 0.04]
    T_flange_target = _pose_matrix(GUESSES["target_mount_to_target_guess"])
    T_flange_target[:3, 3] += [-0.02, 0.01, 0.03]
    Q = _sweep_joints()
    M = []
    for q in Q:
        T = inv_se3(T_mount_cam) @ SOURCE_BASE_OFFSET @ _source_fk(dh, q) @ T_flange_target
        dT = np.eye(4)
        dT[:3, :3] = Rotation.from_rotvec(rng.normal(0, noise_rad, 3)).as_matrix()
        dT[:3, 3] = rng.normal(0, noise_m, 3)
        M.append(T @ dT)
    return _write_source(tmp_path / "src", Q, np.stack(M)), T_mount_cam, T_flange_target


def test_robot_file_fk_is_the_source_dh_formula(rng):
    robot = fgcal.load_robot(ROBOT)
    assert robot.n_joints == 2 and robot.joint_names == ["j1", "j2"]
    assert np.allclose(robot.limits, [[-np.pi, np.pi], [-2 * np.pi, 2 * np.pi]])
    Q = rng.uniform(robot.limits[:, 0], robot.limits[:, 1], size=(200, 2))
    ours = robot.fk(Q)
    theirs = np.stack([_source_fk(NOMINAL_DH, q) for q in Q])
    assert np.abs(ours - theirs).max() < 1e-12
    # not a formula that cannot fail: Craig's modified DH of the same rows differs by decimetres
    craig = fgcal.load_robot({"format": "fgcal-robot/1", "name": "x", "mdh": yaml.safe_load(ROBOT.read_text())["dh"]})
    assert np.abs(craig.fk(Q)[:, :3, 3] - theirs[:, :3, 3]).max() > 0.1


def test_sweeps_and_blocked_split():
    Q = _sweep_joints(n_sweeps=6, n_per=4)
    Q[:, 0] += np.random.default_rng(1).normal(0, 1e-4, len(Q))       # encoder jitter inside a sweep
    sweep = sweeps(Q)
    assert sweep.tolist() == np.repeat(np.arange(6), 4).tolist()
    held = blocked_validation(sweep)
    assert np.flatnonzero(held).tolist() == [8, 9, 10, 11]           # sweep 2, the only one with index 2 mod 4
    one = blocked_validation(sweeps(Q[:8]))                          # two sweeps only: every 5th sample instead
    assert np.flatnonzero(one).tolist() == [4]


def test_synthetic_import_round_trip_and_recovery(tmp_path):
    """A positioner 2-4 mm / 0.3-0.5° off its nominal DH: imported, the graph and the staged solve recover it on the
    held-out sweeps to the noise level; the nominal model with fitted frames cannot."""
    dh = NOMINAL_DH + np.array([[0.0, 0.0, 0.003, 0.006], [-0.004, 0.008, 0.002, 0.005]])
    src, T_mount_cam, T_flange_target = _synthetic(tmp_path, dh)
    ds = fgcal.load_dataset(import_ical_positioner(src, tmp_path / "ds"))
    s = ds.samples
    assert len(s) == 84 and ds.robot.name == "ical_positioner_2axis" and s.joints.shape == (84, 2)
    assert ds.measurement.type == "pose" and ds.measurement.frame == "camera"
    val = s.split == "validation"
    assert val.sum() == 24 and set(np.round(s.joints[val, 0], 6)).isdisjoint(np.round(s.joints[~val, 0], 6))
    assert np.allclose(ds.initial["T_tracker_base"], inv_se3(_pose_matrix(GUESSES["camera_mount_to_camera_guess"]))
                       @ SOURCE_BASE_OFFSET)
    assert np.allclose(ds.initial["T_tool_probe"], _pose_matrix(GUESSES["target_mount_to_target_guess"]))
    cal = ~val
    ff = fit_frames(ds.robot, s.joints[cal], s.measured[cal], "pose", 5e-4, 1e-3, ds.initial["T_tracker_base"],
                    ds.initial["T_tool_probe"])
    nominal = evaluate(ds.robot, ff.T_tracker_base, ff.T_tool_probe, s.joints[val], s.measured[val])
    assert nominal["position_mean_mm"] > 1.0
    for method in ("graph", "staged"):
        res = fgcal.solve(ds, method=method)
        assert res.converged, (method, res.status)
        assert res.metrics["validation"]["position_mean_mm"] < 0.3, method     # noise: 0.1 mm per axis
    # the frames are the source's, in fgcal's directions: T_tracker_base = camera -> DH frame 0 of the positioner
    T_cam_base0 = inv_se3(T_mount_cam) @ SOURCE_BASE_OFFSET
    assert np.abs(ff.T_tracker_base[:3, 3] - T_cam_base0[:3, 3]).max() < 0.01        # moved ~5 cm from the guess
    dR = Rotation.from_matrix(ff.T_tracker_base[:3, :3].T @ T_cam_base0[:3, :3]).magnitude()
    assert np.degrees(dR) < 0.5


def _entry(i: int) -> dict:
    return {"camera_joints": [], "target_joints": [0.1, 0.2 * i],
            "pose": {"x": 0.1, "y": 0.2, "z": 1.0, "qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0}}


@pytest.mark.parametrize(("change", "message"), [
    (lambda d: d["1003"].pop("pose"), r"measurements\.yaml: sample '1003': missing key 'pose'"),
    (lambda d: d["1003"]["pose"].pop("qw"), r"measurements\.yaml: sample '1003': pose: missing key\(s\) \['qw'\]"),
    (lambda d: d["1001"]["pose"].update(x=float("nan")), r"measurements\.yaml: sample '1001': pose: x: expected a "
                                                           r"finite number"),
    (lambda d: d["1002"].update(target_joints=[0.1, float("inf")]), r"sample '1002': target_joints.*finite"),
    (lambda d: d["1002"].update(target_joints=[0.1, 0.2, 0.3]), r"measurements\.yaml: sample '1002': target_joints: "
                                                                 r"expected 2 joint values \[rad\].*got 3"),
    (lambda d: d["1004"].update(target_joints=[0.1, 337.5]),
     r"sample '1004': target_joints: joint 2 = 337\.5 is outside the robot's limits \[-6\.28319, 6\.28319\] rad"),
    (lambda d: d["1000"].update(camera_joints=[0.5]), r"sample '1000': camera_joints has 1 value\(s\); only a fixed "
                                                       r"camera"),
    (lambda d: d["1000"]["pose"].update(qw=2.0), r"sample '1000': pose: qw, qx, qy, qz: quaternion norm is 2"),
    (lambda d: d["1000"].update(temperature=20.0), r"sample '1000': unknown key 'temperature'"),
])
def test_bad_measurements_name_file_and_sample(tmp_path, change, message):
    data = {str(1000 + i): _entry(i) for i in range(6)}
    change(data)
    (tmp_path / "measurements.yaml").write_text(yaml.safe_dump(data))
    (tmp_path / "pose_initial_guesses.yaml").write_text(yaml.safe_dump(GUESSES))
    with pytest.raises(DatasetError, match=message):
        load_ical_positioner(tmp_path)


def test_bad_source_folder_and_guesses(tmp_path, capsys):
    with pytest.raises(DatasetError, match="source folder not found"):
        load_ical_positioner(tmp_path / "missing")
    (tmp_path / "measurements.yaml").write_text(yaml.safe_dump({str(1000 + i): _entry(i) for i in range(6)}))
    with pytest.raises(DatasetError, match=r"pose_initial_guesses\.yaml: file not found|pose_initial_guesses\.yaml"):
        load_ical_positioner(tmp_path)
    (tmp_path / "pose_initial_guesses.yaml").write_text(yaml.safe_dump({"camera_mount_to_camera_guess":
                                                                        GUESSES["camera_mount_to_camera_guess"]}))
    with pytest.raises(DatasetError, match=r"pose_initial_guesses\.yaml: missing key 'target_mount_to_target_guess'"):
        load_ical_positioner(tmp_path)
    (tmp_path / "measurements.yaml").write_text("- a list\n")
    with pytest.raises(DatasetError, match=r"measurements\.yaml: expected a mapping"):
        load_ical_positioner(tmp_path)
    # the CLI: one line on stderr, exit 1, nothing written
    assert main(["import", "ical-positioner", str(tmp_path), "--out", str(tmp_path / "ds")]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "measurements.yaml" in err and not (tmp_path / "ds").exists()


@pytest.fixture(scope="module")
def real_ds(tmp_path_factory):
    if not SRC.is_dir():
        pytest.skip("../shared/datasets/ical-charuco-static/kinematic_calibration is not present")
    out = tmp_path_factory.mktemp("positioner") / "ds"
    assert main(["import", "ical-positioner", str(SRC), "--out", str(out), "-q"]) == 0
    return fgcal.load_dataset(out)


def test_real_import_counts_frames_and_split(real_ds):
    s = real_ds.samples
    raw = yaml.safe_load((SRC / "measurements.yaml").read_text())
    first = raw[next(iter(raw))]
    assert len(s) == len(raw) == 205 and s.joints.shape == (205, 2) and len(np.unique(s.pose_id)) == 205
    assert np.allclose(s.joints[0], first["target_joints"]) and np.allclose(s.measured[0], _pose_matrix(first["pose"]))
    sweep = sweeps(s.joints)
    assert sweep.max() + 1 == 13                                         # 13 joint-1 settings, joint 2 sweeping
    val = s.split == "validation"
    assert sorted(set(sweep[val])) == [2, 6, 10] and val.sum() == 48
    # the source's guesses in fgcal's directions: within the guesses' accuracy (14 cm, 11°) ...
    ev = evaluate(real_ds.robot, real_ds.initial["T_tracker_base"], real_ds.initial["T_tool_probe"], s.joints,
                  s.measured)
    assert ev["position_mean_mm"] < 200 and ev["orientation_mean_deg"] < 15
    # ... while the other directions are a metre or a right angle off
    for Xb, Xt in ((inv_se3(real_ds.initial["T_tracker_base"]), real_ds.initial["T_tool_probe"]),
                   (real_ds.initial["T_tracker_base"], inv_se3(real_ds.initial["T_tool_probe"])),
                   (real_ds.initial["T_tracker_base"] @ inv_se3(SOURCE_BASE_OFFSET), real_ds.initial["T_tool_probe"])):
        wrong = evaluate(real_ds.robot, Xb, Xt, s.joints, s.measured)
        assert wrong["position_mean_mm"] > 900 or wrong["orientation_mean_deg"] > 90
    # and from the guesses the nominal model's fitted frames reach the data's level (~0.4 mm, 0.05°)
    ff = fit_frames(real_ds.robot, s.joints, s.measured, "pose", 5e-4, 1e-3, real_ds.initial["T_tracker_base"],
                    real_ds.initial["T_tool_probe"])
    fitted = evaluate(real_ds.robot, ff.T_tracker_base, ff.T_tool_probe, s.joints, s.measured)
    assert fitted["position_mean_mm"] < 1.0 and fitted["orientation_mean_deg"] < 0.1


def test_real_graph_and_staged_on_held_out_sweeps(real_ds):
    """Measured 2026-12: nominal (frames fitted) 0.401 mm / 0.049°, graph 0.363 mm, staged 0.383 mm held out."""
    s = real_ds.samples
    cal = s.split == "calibration"
    ff = fit_frames(real_ds.robot, s.joints[cal], s.measured[cal], "pose", 5e-4, 1e-3,
                    real_ds.initial["T_tracker_base"], real_ds.initial["T_tool_probe"])
    nominal = evaluate(real_ds.robot, ff.T_tracker_base, ff.T_tool_probe, s.joints[~cal], s.measured[~cal])
    assert nominal["position_mean_mm"] < 1.0
    for method in ("graph", "staged"):
        res = fgcal.solve(real_ds, method=method)
        assert res.converged, (method, res.status)
        whats = [c.what for c in res.choices]
        assert len(whats) == len(set(whats)), whats     # each choice once (the model was listed twice for frames)
        v = res.metrics["validation"]
        assert v["n"] == 48 and res.metrics["n_calibration"] == 157
        assert v["position_mean_mm"] <= 1.02 * nominal["position_mean_mm"], (method, v, nominal)
        assert v["orientation_mean_deg"] < 0.1
