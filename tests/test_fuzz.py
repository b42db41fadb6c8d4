"""Fuzzed loaders (issue 12): seeded mutations of datasets, results, robot files, URDFs, camera files,
simulation configs and importer sources must load cleanly or raise an fgcal error with a one-line message
naming the file: never another exception, never a hang.

The number of fuzzed cases is ``FGCAL_FUZZ_CASES`` (default 400, about 8 s on 2 shared cores; CI: 2,000);
the command surfaces of issue 24 (``fgcal export --source-urdf``, ``fgcal compensate``, ``fgcal plan``'s
arguments: ~0.1 s a case) get ``FGCAL_FUZZ_COMMAND_CASES`` (default 48) of their own.
``benchmarks/fuzz_loaders.py`` runs 20,000+ and writes the counts into docs/reliability.md. Below the fuzz test,
one regression test per failure the issue names.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from fgcal.errors import DatasetError, FgcalError, RobotFileError
from tests.fuzzing import (
    board_dataset_seeds,
    camera_file_seeds,
    camera_xml_seed,
    command_seeds,
    corner_dataset_seed,
    fuzz,
    importer_seeds,
    result_seed,
    robot_seeds,
    sim_config_seeds,
)

N_CASES = int(os.environ.get("FGCAL_FUZZ_CASES", "400"))
N_COMMAND_CASES = int(os.environ.get("FGCAL_FUZZ_COMMAND_CASES", "48"))
TIME_LIMIT_S = 5.0


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz-seeds")


@pytest.fixture(scope="module")
def seeds(work):
    corners = corner_dataset_seed(work, n_calibration=8, n_validation=3)
    return ([corners, result_seed(work, work / "seed-corners"), *board_dataset_seeds(work)] + robot_seeds()
            + importer_seeds() + camera_file_seeds() + [camera_xml_seed()] + sim_config_seeds())


@pytest.fixture(scope="module")
def commands(seeds, work):
    """Seeds of the command surfaces over the result folder of ``seeds`` (written by its fixture)."""
    return command_seeds(work, work / "seed-result")


def test_every_seed_loads_unmutated(seeds, tmp_path):
    from tests.fuzzing import run_case

    outcomes = {s.name: run_case(s, dict(s.files), "none", tmp_path) for s in seeds}
    assert {k: o.kind for k, o in outcomes.items()} == {k: "ok" for k in outcomes}, \
        {k: o.detail for k, o in outcomes.items() if o.kind != "ok"}


@pytest.mark.filterwarnings("error::RuntimeWarning")   # a numpy overflow in a loader is a crash, not a print
def test_fuzzed_loaders_raise_only_fgcal_errors(seeds, tmp_path):
    tally = fuzz(seeds, N_CASES, seed=12, workdir=tmp_path, time_limit_s=TIME_LIMIT_S)
    bad = [f"{o.kind} [{o.seed}] {o.mutation}: {o.detail[:200]}" for o in tally.failures]
    assert not bad, f"{len(bad)} of {N_CASES} cases failed:\n" + "\n".join(bad[:20])
    assert tally.counts.get("fgcal", 0) > N_CASES // 4      # the mutations do hit the checks
    assert tally.counts.get("ok", 0) > 0                    # ... and not everything is refused
    assert tally.unnamed == 0


def test_every_command_seed_runs_unmutated(commands, tmp_path):
    from tests.fuzzing import run_case

    outcomes = {s.name: run_case(s, dict(s.files), "none", tmp_path) for s in commands}
    assert {k: o.kind for k, o in outcomes.items()} == {k: "ok" for k in outcomes}, \
        {k: o.detail for k, o in outcomes.items() if o.kind != "ok"}


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_fuzzed_commands_raise_only_fgcal_errors(commands, seeds, tmp_path):
    """export's source URDF (text, attributes, deleted / repeated elements, deep nesting, cycles), compensate's
    tables and arguments, plan's arguments and cell: one-line fgcal errors naming the file or argument."""
    xml = next(s for s in seeds if s.name == "camera-opencv-xml")
    tally = fuzz([*commands, xml], N_COMMAND_CASES, seed=24, workdir=tmp_path, time_limit_s=TIME_LIMIT_S)
    bad = [f"{o.kind} [{o.seed}] {o.mutation}: {o.detail[:200]}" for o in tally.failures]
    assert not bad, f"{len(bad)} of {N_COMMAND_CASES} cases failed:\n" + "\n".join(bad[:20])
    assert tally.counts.get("fgcal", 0) > N_COMMAND_CASES // 4 and tally.unnamed == 0


def test_a_crash_is_reported_as_one(tmp_path):
    """The harness itself: a loader raising a raw exception, or hanging, is counted as a failure."""
    from tests.fuzzing import Seed, run_case

    def crash(folder: Path) -> None:
        raise KeyError("fx")

    def hang(folder: Path) -> None:
        while True:
            time.sleep(0.01)

    assert run_case(Seed("crash", {}, crash), {}, "-", tmp_path).kind == "crash"
    assert run_case(Seed("hang", {}, hang), {}, "-", tmp_path, time_limit_s=0.2).kind == "hang"


def test_a_numeric_warning_is_recorded_or_a_crash(tmp_path):
    """The benchmark records warnings a case raises (benchmarks/fuzz_loaders.py counts them); under the suite's
    ``error::RuntimeWarning`` filter the same case is a crash."""
    import warnings

    from tests.fuzzing import Seed, run_case

    def overflow(folder: Path) -> None:
        np.ones(2) * 1e308 * 10

    with warnings.catch_warnings():
        warnings.simplefilter("default")
        o = run_case(Seed("warn", {}, overflow), {}, "-", tmp_path)
    assert o.kind == "ok" and len(o.warnings) == 1 and "RuntimeWarning: overflow" in o.warnings[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        assert run_case(Seed("warn", {}, overflow), {}, "-", tmp_path).kind == "crash"


# ---------------------------------------------------------------------------------------------------------
# the failures listed in the issue, one by one

def _yaml(tmp_path: Path, data: bytes) -> Path:
    p = tmp_path / "f.yaml"
    p.write_bytes(data)
    return p


BOMB = b"a: &a [1,1,1,1,1,1,1,1,1]\n" + b"".join(
    f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join([f'*{chr(97 + k)}'] * 9)}]\n".encode() for k in range(8))


@pytest.mark.parametrize(("data", "message"), [
    ("name: café\n".encode("latin-1"), r"not UTF-8 text \(byte 9 is 0xe9\)"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", r"not UTF-8 text|not valid YAML"),
    (b"a: " + b"9" * 5000 + b"\n", r"line 1: integer of 5000 digits"),
    (b"a: " + b"[" * 3000 + b"]" * 3000 + b"\n", r"nested too deeply"),
    (b"a:\n" + b"".join(b"  " * k + b"- \n" for k in range(1, 200)) + b"\n", r"nested (too deeply|deeper)"),
    (BOMB, r"expands to more than"),
    (b"a: &a [1, *a]\n", r"refers to the node that contains it"),
    (b"a: 2020-13-45\n", r"cannot be read \(month must be in 1..12\)"),
])
def test_read_yaml_refuses_hostile_files(tmp_path, data, message):
    from fgcal.io.yamlio import read_yaml

    t0 = time.perf_counter()
    with pytest.raises(DatasetError, match=message):
        read_yaml(_yaml(tmp_path, data), DatasetError)
    assert time.perf_counter() - t0 < 5


def test_read_yaml_reads_utf16_with_bom(tmp_path):
    from fgcal.io.yamlio import read_yaml

    assert read_yaml(_yaml(tmp_path, "a: 1\n".encode("utf-16")), DatasetError) == {"a": 1}


def test_urdf_cycle_is_an_error_not_a_hang(tmp_path):
    from fgcal.io.urdf import robot_from_urdf

    p = tmp_path / "cycle.urdf"
    p.write_text('<robot name="c"><link name="base"/><link name="a"/><link name="b"/>'
                 '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/>'
                 '<limit lower="-1" upper="1"/></joint>'
                 '<joint name="j2" type="revolute"><parent link="b"/><child link="a"/>'
                 '<limit lower="-1" upper="1"/></joint></robot>')
    with pytest.raises(RobotFileError, match="form a cycle"):
        robot_from_urdf(p, "base", "b")


@pytest.mark.parametrize(("edit", "message"), [
    ({"squares_x": float("inf")}, r"squares_x: expected an integer"),
    ({"squares_x": 40000, "squares_y": 40000}, r"squares_x: must be an integer in 1..1000"),
    ({"squares_x": 400, "squares_y": 400}, r"needs 80000 marker ids but DICT_5X5_100 has ids 0..99"),
    ({"square_length": "abc"}, r"square_length: expected a number \[m\]"),
    ({"marker_length": -0.01}, r"marker_length: must be > 0"),
    ({"dictionary": ["DICT_4X4_50"]}, r"dictionary: expected text"),
])
def test_board_values_are_checked(edit, message):
    from fgcal.vision.boards import board_spec_from_dict

    spec = {"type": "charuco", "squares_x": 7, "squares_y": 5, "square_length": 0.04, "marker_length": 0.03,
            "dictionary": "DICT_5X5_100", **edit}
    t0 = time.perf_counter()
    with pytest.raises(DatasetError, match=message):
        board_spec_from_dict(spec, "target", DatasetError)
    assert time.perf_counter() - t0 < 2


@pytest.mark.parametrize(("markers", "message"), [
    ({"x": {"xyz": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0]}}, r"markers: expected an integer, got text 'x'"),
    ({0: {"xyz": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0]}, 1: {"xyz": "abc", "quat_wxyz": [1, 0, 0, 0]}},
     r"markers.1.xyz: expected 3 numbers"),
    ({0: {"xyz": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0]}, 1: {"matrix": (2 * np.eye(4)).tolist()}},
     r"markers.1.matrix: not a rigid transform"),
    ({0: {"xyz": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0]}, 1e300: {"xyz": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0]}},
     r"integer too large"),
    ({0: {"xyz": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0]}, -3: {"xyz": [0, 0, 0], "quat_wxyz": [1, 0, 0, 0]}},
     r"marker id -3 is not in a marker map"),
])
def test_marker_map_values_are_checked(markers, message):
    from fgcal.vision.targets import marker_map_from_dict

    data = {"type": "marker-map", "dictionary": "DICT_4X4_50", "marker_length": 0.05, "markers": markers}
    with pytest.raises(DatasetError, match=message):
        marker_map_from_dict(data, "target", DatasetError)


@pytest.mark.parametrize(("edit", "message"), [
    ({"dist": "abc"}, r"camera.dist: expected 4 or 5 numbers"),
    ({"dist": ["a", 0, 0, 0, 0]}, r"camera.dist: expected numbers"),
    ({"width": 1280.7}, r"camera.width: expected an integer, got 1280.7"),
    ({"width": 2**80}, r"camera.width: integer too large"),
    ({"fx": float("nan")}, r"camera.fx: expected a finite number"),
    ({"fx": True}, r"camera.fx: expected a number \[px\], got a boolean"),
    ({"height": 0}, r"camera.height: must be an integer in 1..100000"),
])
def test_camera_values_are_checked(edit, message):
    from fgcal.vision.camera import Camera

    cam = {"width": 1280, "height": 720, "fx": 950.0, "fy": 950.0, "cx": 640.0, "cy": 360.0, **edit}
    with pytest.raises(DatasetError, match=message):
        Camera.from_dict(cam, "camera", DatasetError)


def test_width_as_whole_float_is_fine():
    from fgcal.vision.camera import Camera

    cam = Camera.from_dict({"width": 1280.0, "height": 720, "fx": 950, "fy": 950, "cx": 640, "cy": 360})
    assert cam.width == 1280 and isinstance(cam.width, int)


@pytest.fixture(scope="module")
def small_ds(tmp_path_factory) -> Path:
    from fgcal.sim.simulate import load_sim_config, simulate
    from tests.fuzzing import REPO

    cfg = load_sim_config(REPO / "configs/sim/paper_ur5_ram.yaml",
                          {"mode": "corners", "n_calibration": 8, "n_validation": 3})
    return simulate(cfg, tmp_path_factory.mktemp("fz") / "ds")


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    return Path(shutil.copytree(src, dst))


def test_truth_joints_must_be_finite(tmp_path, small_ds):
    import yaml

    import fgcal

    ds = _copy(small_ds, tmp_path / "ds")
    truth = yaml.safe_load((ds / "truth.yaml").read_text())
    truth["joints"][3][2] = float("nan")
    (ds / "truth.yaml").write_text(yaml.safe_dump(truth))
    with pytest.raises(DatasetError, match=r"truth.yaml: joints\[3\]: contains NaN or inf"):
        fgcal.load_dataset(ds)


@pytest.mark.parametrize(("cell", "message"), [
    ("1e300", r"samples.csv line 2: pose_id: integer too large"),
    ("2.5", r"samples.csv line 2: pose_id: expected an integer, got 2.5"),
    ("-1", r"samples.csv line 2: pose_id: must be an integer in 0.."),
    ("x" * 10_000, r"samples.csv line 2: not valid CSV \(field larger than field limit"),
])
def test_samples_csv_cells(tmp_path, small_ds, cell, message):
    import fgcal

    ds = _copy(small_ds, tmp_path / "ds")
    lines = (ds / "samples.csv").read_text().splitlines()
    header = lines[0].split(",")
    row = lines[1].split(",")
    row[header.index("pose_id")] = cell
    (ds / "samples.csv").write_text("\n".join([lines[0], ",".join(row), *lines[2:]]) + "\n")
    with pytest.raises(DatasetError, match=message):
        fgcal.load_dataset(ds)


def test_messages_are_one_line_whatever_the_input(tmp_path, small_ds):
    import fgcal

    ds = _copy(small_ds, tmp_path / "ds")
    lines = (ds / "samples.csv").read_text().splitlines()
    (ds / "samples.csv").write_text("\n".join([lines[0], '"img\nwith\u2028breaks.png"' + lines[1][lines[1].index(","):],
                                               *lines[2:]]) + "\n")
    with pytest.raises(FgcalError) as exc:
        fgcal.load_dataset(ds)
    msg = str(exc.value)
    assert len(msg.splitlines()) == 1 and "samples.csv line 2: image" in msg and "control characters" in msg
    with pytest.raises(FgcalError) as exc:       # a path with a line break, echoed escaped
        fgcal.load_dataset(tmp_path / "two\nlines\x1b[31m")
    assert len(str(exc.value).splitlines()) == 1 and "two\\nlines\\x1b" in str(exc.value)


def test_nul_in_a_path(tmp_path):
    import fgcal

    with pytest.raises(FgcalError):
        fgcal.load_dataset(str(tmp_path / "a\x00b"))
    with pytest.raises(RobotFileError, match="NUL"):
        fgcal.load_robot(tmp_path / "a\x00b.yaml")


def test_duplicate_joint_names(tmp_path):
    import yaml

    import fgcal
    from tests.fuzzing import REPO

    robot = yaml.safe_load((REPO / "configs/robots/ur5.yaml").read_text())
    key = "joints" if "joints" in robot else "dh"
    robot[key][1]["name"] = robot[key][0]["name"] = "j"
    (tmp_path / "r.yaml").write_text(yaml.safe_dump(robot))
    with pytest.raises(RobotFileError, match=r"joint name\(s\) \['j'\] used more than once"):
        fgcal.load_robot(tmp_path / "r.yaml")


# ---------------------------------------------------------------------------------------------------------
# unknown keys (issue 12: never silently accepted)

#: YAML files whose mappings are fgcal's own formats: a near-miss key anywhere must be refused
_CHECKED_FILES = ("dataset.yaml", "robot.yaml", "sim.yaml", "ur5.yaml", "ur10.yaml")
#: mappings whose keys are data, not a schema (marker ids, truth extras), and provenance written by tools
_FREE_FORM = {("markers",), ("target", "markers"), ("robot", "calibration", "reasons")}


def _string_key_mappings(tree, path=()):
    """Paths of every mapping in ``tree`` whose keys are all strings (a schema, not an id table)."""
    if isinstance(tree, dict):
        if tree and all(isinstance(k, str) for k in tree) and path[-1:] != ("markers",):
            yield path
        for k, v in tree.items():
            yield from _string_key_mappings(v, (*path, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _string_key_mappings(v, (*path, i))


def test_a_near_miss_key_anywhere_is_an_error_naming_file_key_and_the_closest(seeds, tmp_path):
    """Every mapping of every dataset.yaml / robot file / sim config seed: a misspelt copy of one of its keys
    is refused with the file, the key, 'did you mean' the right key, and the allowed keys."""
    import yaml

    from tests.fuzzing import run_case

    checked, accepted = 0, []
    for seed in seeds:
        for rel, data in seed.files.items():
            if Path(rel).name not in _CHECKED_FILES:
                continue
            tree = yaml.safe_load(data)
            for path in _string_key_mappings(tree):
                node = tree
                for p in path:
                    node = node[p]
                key = sorted(node)[0]
                bad = next(key + c for c in "sz_" if key + c not in node)    # one letter off: difflib finds it
                node[bad] = node[key]
                files = {**seed.files, rel: yaml.safe_dump(tree, sort_keys=False).encode()}
                out = run_case(seed, files, f"{rel}: {path} + {bad}", tmp_path)
                del node[bad]
                checked += 1
                if not (out.kind == "fgcal" and f"unknown key {bad!r}" in out.detail and Path(rel).name in out.detail
                        and f"did you mean {key!r}" in out.detail and "allowed keys: " in out.detail):
                    accepted.append(f"[{seed.name}] {rel} {'.'.join(map(str, path)) or '<top>'} + {bad!r}: "
                                    f"{out.kind} {out.detail[:160]}")
    assert checked > 40
    assert not accepted, f"{len(accepted)} of {checked} near-miss keys not refused as expected:\n" + \
        "\n".join(accepted[:30])


@pytest.mark.parametrize(("text", "message"), [
    ("formt: fgcal-dataset/1\n", r"format: expected"),
    ("format: fgcal-dataset/1\ncamra: {}\n", r"dataset\.yaml: unknown key 'camra' \(did you mean 'camera'\?\); "
     r"allowed keys: calibration_board, camera, "),
    ("format: fgcal-dataset/1\nnoise: {pixel_sgma: 0.3}\n", r"dataset\.yaml: noise: unknown key 'pixel_sgma' "
     r"\(did you mean 'pixel_sigma'\?\)"),
    ("format: fgcal-dataset/1\nmeasurement: {type: pose, sigma_xy: 1.0e-5}\n",
     r"measurement: unknown key 'sigma_xy' \(did you mean 'sigma_xyz'\?\)"),
    ("format: fgcal-dataset/1\ninitial: {T_base_camera: {matrix: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}\n",
     r"initial: unknown key 'T_base_camera' \(did you mean 'T_base_cam'\?\)"),
    ("format: fgcal-dataset/1\n7: x\n", r"dataset\.yaml: unknown key 7; allowed keys"),
])
def test_unknown_dataset_keys(tmp_path, text, message):
    import fgcal

    (tmp_path / "dataset.yaml").write_text(text)
    with pytest.raises(DatasetError, match=message):
        fgcal.load_dataset(tmp_path)


# ---------------------------------------------------------------------------------------------------------
# the result loader: a typed reader per key

def _edit_result(tree: dict, path: tuple, value) -> None:
    node = tree
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


@pytest.mark.parametrize(("path", "value", "message"), [
    (("converged",), "yes", r"calibration\.yaml: converged: expected true or false, got 'yes'"),
    (("method",), ["staged"], r"calibration\.yaml: method: expected"),
    (("parameters", 1, "sigma"), "abc", r"calibration\.yaml: parameters\[1\]\.sigma: expected a number"),
    (("parameters", 0, "value"), float("inf"), r"calibration\.yaml: parameters\[0\]\.value: expected a finite"),
    (("parameters", 2, "nme"), "x", r"parameters\[2\]: unknown key 'nme' \(did you mean 'name'\?\)"),
    (("identifiability", "rank"), 1.5, r"calibration\.yaml: identifiability\.rank: expected an integer"),
    (("identifiability", "singular_values"), "big", r"identifiability\.singular_values: expected"),
    (("history", 0, "cost_name"), "joy", r"calibration\.yaml: history\[0\]\.cost_name: expected one of"),
    (("history", 1, "iteration"), -2, r"history\[1\]\.iteration: must be an integer in 0\.\.1000000, got -2"),
    (("skipped",), {"a": 1}, r"calibration\.yaml: skipped: expected a list"),
    (("timings_s", "total"), "fast", r"calibration\.yaml: timings_s\.total: expected a number \[s\]"),
    (("verdict", "status"), "great", r"calibration\.yaml: verdict\.status: expected one of"),
    (("verdict", "predicted_position_error_mm"), -1.0, r"verdict\.predicted_position_error_mm: must be >= 0"),
    (("transforms", "T_base_cam"), {"xyz": [0, 0]}, r"calibration\.yaml: transforms\.T_base_cam"),
    (("correlation",), [[1.0]], r"calibration\.yaml: correlation: expected"),
    (("colour",), "red", r"calibration\.yaml: unknown key 'colour'; allowed keys: camera, converged"),
])
def test_result_loader_names_file_and_key(seeds, tmp_path, path, value, message):
    import yaml

    from fgcal.records.result import ResultError, load_result
    from tests.fuzzing import write_case

    seed = next(s for s in seeds if s.name == "result")
    tree = yaml.safe_load(seed.files["calibration.yaml"])
    _edit_result(tree, path, value)
    write_case({**seed.files, "calibration.yaml": yaml.safe_dump(tree).encode()}, tmp_path)
    with pytest.raises(ResultError, match=message):
        load_result(tmp_path)


def test_result_loader_reads_residual_cells(seeds, tmp_path):
    from fgcal.records.result import ResultError, load_result
    from tests.fuzzing import write_case

    seed = next(s for s in seeds if s.name == "result")
    write_case(dict(seed.files), tmp_path)
    back = load_result(tmp_path)            # the unedited folder loads, with NaN sigmas of the staged method
    assert back.method == "staged" and np.isnan(back.parameter_sigmas).all() and len(back.residuals.du) > 0
    lines = seed.files["residuals.csv"].decode().splitlines()
    lines[2] = ",".join(lines[2].split(",")[:3] + ["1e400", "0"])
    (tmp_path / "residuals.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ResultError, match=r"residuals\.csv line 3: "):
        load_result(tmp_path)


def test_sim_config_overrides_are_checked_like_keys():
    """An override is a key like any other: configurations' keys go there, a misspelt one is refused (an
    override ``min_markers`` used to land at the top level, silently ignored)."""
    from fgcal.sim.simulate import SimConfigError, load_sim_config
    from tests.fuzzing import REPO

    path = REPO / "configs" / "sim" / "paper_ur5_ram.yaml"
    assert load_sim_config(path, {"min_markers": 2, "n_calibration": 5}).min_markers == 2
    with pytest.raises(SimConfigError, match=r"paper_ur5_ram\.yaml: unknown key 'min_marker'; allowed keys: T_tool"):
        load_sim_config(path, {"min_marker": 2})


def test_a_huge_twist_is_refused_before_any_arithmetic(tmp_path):
    """A twist number of 1e300 (a fuzz case) overflowed numpy's norm (RuntimeWarning) before the joint checks;
    it is refused with the file and joint named instead."""
    import warnings

    import yaml

    from fgcal.io.robot_file import load_robot
    from tests.fuzzing import REPO

    data = yaml.safe_load((REPO / "configs" / "robots" / "ur5.yaml").read_text())
    data["joints"][1]["twist"][2] = 1e300
    path = tmp_path / "ur5.yaml"
    path.write_text(yaml.safe_dump(data))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(RobotFileError, match=r"ur5\.yaml: joints\[1\]\.twist: numbers must be within ±1e\+06"):
            load_robot(path)
