"""Issue 24's table, row by row: the input surfaces added after the loaders' fuzz layer (camera files, target
blocks, source URDFs of fgcal export, fgcal compensate / plan arguments, an empty calibration split, board
calibration images, unconverged results) exit 1 with one line naming the file and the key / row / argument.

Every case runs ``fgcal.cli.main.main`` in-process (a traceback fails the test as an exception), except the two
that check what a separate process prints (no numpy warning lines).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fgcal.cli.main import main
from tests.fuzzing import REPO
from tests.test_cli_bad_input import _one_error_line as _one_line


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("surfaces")


@pytest.fixture(scope="module")
def corners_ds(work) -> Path:
    from fgcal.sim.simulate import load_sim_config, simulate

    cfg = load_sim_config(REPO / "configs/sim/paper_ur5_ram.yaml", {"mode": "corners", "n_calibration": 10,
                                                                    "n_validation": 3})
    return simulate(cfg, work / "corners")


@pytest.fixture(scope="module")
def result(work, corners_ds) -> Path:
    assert main(["solve", str(corners_ds), "--method", "staged", "--out", str(work / "res"), "-q"]) == 0
    return work / "res"


def _copy_ds(src: Path, dst: Path, edit=None) -> Path:  # noqa: ANN001
    shutil.copytree(src, dst)
    if edit is not None:
        data = yaml.safe_load((dst / "dataset.yaml").read_text())
        edit(data, dst)
        (dst / "dataset.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return dst




# ---------------------------------------------------------------------------------------------------------
# dataset.yaml: target blocks, camera files, the split

@pytest.mark.parametrize("block, value, needle", [
    ("target", ["charuco"], "target.type: expected one of"),
    ("target", {"a": 1}, "target.type: expected one of"),
    ("target", 7, "target.type: expected one of"),
    ("target", "charucco", "(did you mean 'charuco'?)"),
])
def test_a_type_tag_that_is_not_text_is_one_line(capsys, tmp_path, corners_ds, block, value, needle):
    ds = _copy_ds(corners_ds, tmp_path / "ds", lambda d, _: d[block].__setitem__("type", value))
    assert main(["solve", str(ds), "--out", str(tmp_path / "r"), "-q"]) == 1
    _one_line(capsys, "dataset.yaml", needle)


XML = """<?xml version="1.0"?>
<opencv_storage>
<image_width>1280</image_width>
<image_height>720</image_height>
<camera_matrix type_id="opencv-matrix"><rows>3</rows><cols>3</cols><dt>d</dt>
<data>{k}</data></camera_matrix>
<distortion_coefficients type_id="opencv-matrix"><rows>1</rows><cols>5</cols><dt>d</dt>
<data>{d}</data></distortion_coefficients>
</opencv_storage>
"""
K_TEXT = "950. 0. 640. 0. 950. 360. 0. 0. 1."


@pytest.mark.parametrize("k, d, needle", [
    ("950. 0. 640. 0. 950. 360. 0. 0.", "0 0 0 0 0", "camera_matrix.data: 8 numbers for rows x cols = 3 x 3"),
    (K_TEXT, "0 0 0", "distortion_coefficients.data: 3 numbers for rows x cols = 1 x 5"),
    (K_TEXT, " ".join(["0"] * 5000), "distortion_coefficients.data: 5000 items"),
])
def test_opencv_xml_camera_file_counts_are_checked_before_opencv(capsys, tmp_path, corners_ds, k, d, needle):
    def edit(data: dict, folder: Path) -> None:
        (folder / "camera.xml").write_text(XML.format(k=k, d=d))
        data["camera"] = {"file": "camera.xml"}

    ds = _copy_ds(corners_ds, tmp_path / "ds", edit)
    assert main(["solve", str(ds), "--out", str(tmp_path / "r"), "-q"]) == 1
    _one_line(capsys, "camera.xml", needle)


def test_the_xml_reader_reads_what_it_did(tmp_path):
    from fgcal.io.camera_file import load_camera_file

    p = tmp_path / "cam.xml"
    p.write_text(XML.format(k=K_TEXT, d="0.1 -0.2 0.001 0.002 0.03"))
    cam = load_camera_file(p)
    assert (cam.width, cam.height, cam.fx, cam.cy) == (1280, 720, 950.0, 360.0)
    np.testing.assert_allclose(cam.dist, [0.1, -0.2, 0.001, 0.002, 0.03])


@pytest.mark.parametrize("method", ["graph", "staged"])
def test_a_solve_with_no_calibration_rows_says_which_split_is_empty(capsys, tmp_path, corners_ds, method):
    def edit(data: dict, folder: Path) -> None:
        p = folder / "samples.csv"
        p.write_text(p.read_text().replace(",calibration,", ",validation,"))

    ds = _copy_ds(corners_ds, tmp_path / "ds", edit)
    assert main(["solve", str(ds), "--method", method, "--out", str(tmp_path / "r"), "-q"]) == 1
    _one_line(capsys, "samples.csv", "no calibration rows", "'validation'", "mark some rows 'calibration'")


def test_board_calibration_names_the_image_files(tmp_path):
    import cv2

    from fgcal.errors import DetectionError
    from fgcal.vision.boards import CharucoBoardSpec
    from fgcal.vision.intrinsics import calibrate_board

    for k in range(3):
        cv2.imwrite(str(tmp_path / f"cal_{k}.png"), np.full((60, 80), 128, np.uint8))
    (tmp_path / "broken.png").write_bytes(b"not a png")
    board = CharucoBoardSpec.from_dict({"type": "charuco", "squares_x": 5, "squares_y": 4, "square_length": 0.04,
                                        "marker_length": 0.03, "dictionary": "DICT_4X4_50"})
    with pytest.raises(DetectionError) as exc:
        calibrate_board(sorted(str(p) for p in tmp_path.iterdir()), board)
    msg = str(exc.value)
    assert len(msg.splitlines()) == 1 and "only 0 usable images of 4" in msg
    assert "broken.png: unreadable" in msg and "cal_0.png: no ChArUco corners" in msg


# ---------------------------------------------------------------------------------------------------------
# source URDFs of fgcal export

def _urdf_with(tmp_path: Path, name: str, extra: str) -> Path:
    text = (REPO / "tests/data/test_arm.urdf").read_text().replace("</robot>", extra + "</robot>")
    p = tmp_path / name
    p.write_text(text)
    return p


def test_a_deeply_nested_source_urdf_is_one_line_not_a_recursion_error(capsys, tmp_path, result):
    p = _urdf_with(tmp_path, "deep.urdf", '<link name="deep">' + "<a>" * 100_000 + "</a>" * 100_000 + "</link>")
    assert main(["export", str(result), "--format", "urdf", "--source-urdf", str(p), "--out",
                 str(tmp_path / "o.urdf"), "--approximate", "-q"]) == 1
    _one_line(capsys, "deep.urdf", "nested 65 levels deep", "at most 64")
    assert not (tmp_path / "o.urdf").exists()


def test_a_cycle_in_the_source_urdf_is_an_error_naming_the_joints(capsys, tmp_path, result):
    p = _urdf_with(tmp_path, "cycle.urdf", '<link name="x"/><link name="y"/>'
                   '<joint name="jx" type="fixed"><parent link="x"/><child link="y"/></joint>'
                   '<joint name="jy" type="fixed"><parent link="y"/><child link="x"/></joint>')
    assert main(["export", str(result), "--format", "urdf", "--source-urdf", str(p), "--out",
                 str(tmp_path / "o.urdf"), "--approximate", "-q"]) == 1
    _one_line(capsys, "cycle.urdf", "joints 'jx', 'jy' form a cycle", "must be a tree")


def test_urdf_structure_readers():
    import xml.etree.ElementTree as ET

    from fgcal import validate
    from fgcal.errors import RobotFileError

    assert validate.tree_cycle({"b": "a", "c": "b"}) is None
    assert validate.tree_cycle({f"l{k}": f"l{k - 1}" for k in range(1, 200_000)}) is None    # no recursion
    assert sorted(validate.tree_cycle({"a": "c", "b": "a", "c": "b", "d": "a"})) == ["a", "b", "c"]
    root = ET.fromstring("<r>" + "<a>" * 10 + "</a>" * 10 + "</r>")
    assert validate.xml_depth(root, "f", RobotFileError) == 11
    with pytest.raises(RobotFileError, match="f: elements nested 6 levels deep"):
        validate.xml_depth(root, "f", RobotFileError, max_depth=5)


# ---------------------------------------------------------------------------------------------------------
# fgcal compensate / plan arguments

@pytest.fixture(scope="module")
def commands(work) -> dict[str, Path]:
    files = {"joints": "q1,q2,q3,q4,q5,q6\n0,-1.5,1.5,0,1.5,0\n1e300,0,0,0,0,0\n",
             "poses": "x,y,z,qw,qx,qy,qz\n1e300,0,0,1,0,0,0\n",
             "quaternion": "x,y,z,qw,qx,qy,qz\n0.4,0.1,0.3,1e300,0,0,0\n",
             "pose": "x,y,z,qw,qx,qy,qz\n0.4,0.1,0.3,1,0,0,0\n",
             "nan": "q1,q2,q3,q4,q5,q6\nnan,0,0,0,0,0\n",
             "latin1": "q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0 é\n"}
    out = {}
    for name, text in files.items():
        out[name] = work / f"{name}.csv"
        out[name].write_bytes(text.encode("latin-1"))
    return out


@pytest.mark.parametrize("source, extra, needle", [
    ("joints", [], "joints.csv row 2 column 'q1': 1e300 is outside -100 .. 100 [rad or m]"),
    ("nan", [], "nan.csv row 1 column 'q1': NaN or inf"),
    ("latin1", [], "latin1.csv: cannot read"),
    ("poses", ["--seed", "0,-1.5,1.5,0,1.5,0"], "poses.csv row 1 column 'x': 1e300 is outside -1000 .. 1000 [m]"),
    ("quaternion", ["--seed", "0,-1.5,1.5,0,1.5,0"], "quaternion.csv row 1 column 'qw': 1e300 is outside"),
    ("pose", ["--seed", "0,0,0,0,0,1e300"], "--seed '0,0,0,0,0,1e300': joint values must be within"),
    ("joints", ["--position-tol-mm", "nan"], "--position-tol-mm: expected a finite number"),
    ("joints", ["--rotation-tol-deg", "-1"], "--rotation-tol-deg: must be in [1e-12, 180.0]"),
])
def test_compensate_arguments_and_rows_are_bounded(capsys, tmp_path, result, commands, source, extra, needle):
    flag = "--poses" if source in ("poses", "pose", "quaternion") else "--joints"
    assert main(["compensate", str(result), flag, str(commands[source]), "--out", str(tmp_path / "c.csv"),
                 *extra, "-q"]) == 1
    _one_line(capsys, needle)
    assert not (tmp_path / "c.csv").exists()


def test_compensate_overflow_prints_no_numpy_warning(tmp_path, result, commands):
    """The issue's case in a separate process: no RuntimeWarning lines before fgcal's one line."""
    proc = subprocess.run([sys.executable, "-m", "fgcal", "compensate", str(result), "--poses", str(commands["poses"]),
                           "--seed", "0,-1.5,1.5,0,1.5,0", "--out", str(tmp_path / "c.csv")],
                          capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 1 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Warning" not in proc.stderr


def test_library_warnings_become_one_debug_line():
    code = ("import logging, sys, numpy as np\n"
            "from fgcal.cli.main import _warnings_logged\n"
            "logging.basicConfig(level=logging.DEBUG, stream=sys.stdout, format='%(name)s %(message)s')\n"
            "with _warnings_logged():\n"
            "    np.ones(2) * 1e308 * 10\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert proc.stdout.strip().splitlines() == [proc.stdout.strip()]
    assert proc.stdout.startswith("fgcal.warnings RuntimeWarning at <string>:5: overflow encountered in multiply")


@pytest.mark.parametrize("extra, needle", [
    (["-n", "5", "--candidates", "100000000"], "--candidates: must be an integer in 1..200000, got 100000000"),
    (["-n", "0"], "--n-poses: must be an integer in 1..1000, got 0"),
    (["-n", "5", "--seed", "-1"], "--seed: must be an integer in 0..4294967295, got -1"),
    (["-n", "5", "--max-view-angle-deg", "nan"], "--max-view-angle-deg: expected a finite number"),
    (["--target-mm", "inf"], "--target-mm: expected a finite number"),
    (["-n", "5", "--limits-deg", "nan,1"], "--limits-deg: expected a finite number"),
])
def test_plan_arguments_are_bounded_before_any_work(capsys, tmp_path, extra, needle):
    assert main(["plan", str(REPO / "configs/sim/paper_ur5_ram.yaml"), *extra, "--out", str(tmp_path / "p"),
                 "-q"]) == 1
    _one_line(capsys, needle)
    assert not (tmp_path / "p").exists()


# ---------------------------------------------------------------------------------------------------------
# results that are not CALIBRATED

@pytest.fixture(scope="module")
def unconverged(work, result) -> Path:
    out = work / "res-not-converged"
    shutil.copytree(result, out)
    data = yaml.safe_load((out / "calibration.yaml").read_text())
    data["converged"] = False
    data["verdict"].update(status="not converged", calibrated=False, reasons=["the solver stopped at 100 iterations"])
    (out / "calibration.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return out


@pytest.mark.parametrize("quiet", [[], ["-q"]])
@pytest.mark.parametrize("command", [["export", "--format", "dh"], ["compensate", "--joints", "J"]])
def test_an_unconverged_result_is_refused_also_with_quiet(capsys, tmp_path, unconverged, commands, command, quiet):
    argv = [command[0], str(unconverged), *[str(commands["joints"]) if a == "J" else a for a in command[1:]],
            "--out", str(tmp_path / "out"), *quiet]
    assert main(argv) == 1
    _one_line(capsys, "res-not-converged", "NOT CONVERGED", "the solver stopped at 100 iterations",
              "--allow-uncalibrated")
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------------------
# what the 24,000-case benchmark found (benchmarks/fuzz_loaders.py, 2026-12-24): one regression test each

def test_compensate_with_an_empty_file_name(capsys, tmp_path, result):
    assert main(["compensate", str(result), "--joints", "", "--out", str(tmp_path / "c.csv"), "-q"]) == 1
    _one_line(capsys, "empty file name: give a CSV file, or '-' for standard input")


def test_result_check_values_must_be_a_mapping(tmp_path, result):
    from fgcal.errors import FgcalError
    from fgcal.records.result import load_result

    out = tmp_path / "res"
    shutil.copytree(result, out)
    data = yaml.safe_load((out / "calibration.yaml").read_text())
    data["verdict"]["checks"][0]["values"] = 1e8
    (out / "calibration.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(FgcalError, match=r"calibration.yaml: verdict.checks\[0\].values: expected a mapping"):
        load_result(out)


def test_a_negative_zero_sigma_is_zero(tmp_path):
    from fgcal.sim.simulate import load_sim_config

    cfg = load_sim_config(REPO / "configs/sim/paper_ur5_ram.yaml", {"actual_robot": {"sigma_omega": -0.0}})
    assert cfg is not None


def test_an_empty_joint_range_names_where_it_came_from(capsys, tmp_path):
    assert main(["plan", str(REPO / "configs/sim/paper_ur5_ram.yaml"), "-n", "5", "--out", str(tmp_path / "p"),
                 "--q-center-deg", "0,0,0,0,0,1000", "--q-spread-deg", "1,1,1,1,1,1", "-q"]) == 1
    _one_line(capsys, "--q-center-deg / --q-spread-deg: joint(s) [6]: the requested range lies outside")


def test_sim_config_numbers_that_overflow_fk_are_refused():
    from fgcal.errors import FgcalError
    from fgcal.sim.simulate import load_sim_config

    path = REPO / "configs/sim/eye_in_hand_charuco.yaml"
    cfg = yaml.safe_load(path.read_text())["configurations"]
    cfg["q_center"][2] = -1e300
    with pytest.raises(FgcalError, match=r"configurations.q_center: joint values must be within -100 .. 100"):
        load_sim_config(path, {"configurations": cfg})
    with pytest.raises(FgcalError, match=r"camera_placement.up_m: must be within -1000 .. 1000"):
        load_sim_config(REPO / "configs/sim/paper_ur5_ram.yaml", {"camera_placement": {"up_m": -1e300}})
