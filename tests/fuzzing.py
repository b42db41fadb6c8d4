"""Seeded mutation fuzzing of fgcal's loaders (shared by tests/test_fuzz.py and benchmarks/fuzz_loaders.py).

A *seed* is a small valid input (a dataset folder, a robot file, a URDF + robot file, an importer's source
folder) held as ``{relative path: bytes}`` together with the loader that reads it. :func:`mutate` derives a
hostile variant with one of a few dozen seeded mutations (bytes, YAML values, CSV cells, files, images);
:func:`run_case` writes it to a temp folder, runs the loader under a time limit and classifies the outcome:

- ``"ok"``: loaded (the input was still valid, or fgcal accepted it),
- ``"fgcal"``: an :class:`fgcal.errors.FgcalError` with a one-line message,
- ``"multiline"``: an FgcalError whose message spans several lines (a failure),
- ``"crash"``: any other exception (a failure; its signature is kept),
- ``"hang"``: the per-case time limit was hit (a failure).
"""

from __future__ import annotations

import copy
import csv
import io
import os
import shutil
import signal
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "datasets"


@dataclass
class Seed:
    """A valid input: its files (relative path -> bytes) and the loader to run on the folder they are in."""

    name: str
    files: dict[str, bytes]
    load: Callable[[Path], Any]


@dataclass
class Outcome:
    kind: str                      # ok | fgcal | multiline | crash | hang
    seed: str
    mutation: str
    seconds: float
    detail: str = ""               # error message, or the crash signature
    named: bool = True             # the fgcal message names the file / folder
    warnings: list[str] = field(default_factory=list)   # Python / numpy warnings the case raised (file:line text)


@dataclass
class Tally:
    counts: dict[str, int] = field(default_factory=dict)
    failures: list[Outcome] = field(default_factory=list)
    signatures: dict[str, int] = field(default_factory=dict)
    unnamed: int = 0
    unnamed_examples: list[str] = field(default_factory=list)
    slowest_s: float = 0.0
    warned: int = 0                                       # cases that raised a warning (the CLI logs it at debug)
    warning_examples: dict[str, str] = field(default_factory=dict)   # warning -> first "[seed] mutation"

    def add(self, o: Outcome) -> None:
        self.counts[o.kind] = self.counts.get(o.kind, 0) + 1
        if o.warnings:
            self.warned += 1
            for w in o.warnings:
                self.warning_examples.setdefault(w, f"[{o.seed}] {o.mutation}")
        self.slowest_s = max(self.slowest_s, o.seconds)
        if o.kind == "fgcal" and not o.named:
            self.unnamed += 1
            if len(self.unnamed_examples) < 20:
                self.unnamed_examples.append(f"[{o.seed}] {o.mutation}: {o.detail[:200]}")
        if o.kind in ("crash", "hang", "multiline"):
            self.failures.append(o)
            key = f"{o.kind}: {o.detail.splitlines()[0][:160] if o.detail else ''}"
            self.signatures[key] = self.signatures.get(key, 0) + 1


# ---------------------------------------------------------------------------------------------------------
# seeds

def _folder_files(root: Path, skip: tuple[str, ...] = ()) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and not any(part in skip for part in p.relative_to(root).parts)}


def _load_dataset_and_prepare(folder: Path) -> Any:
    """load_dataset + the problem of a calibration run (what every solve starts from: intrinsics, detection,
    the split; a run with no calibration data is refused here)."""
    import fgcal
    from fgcal.solvers.pipeline import CalibrationRun

    ds = fgcal.load_dataset(folder)
    return CalibrationRun(ds).problem


def _load_robot_file(folder: Path) -> Any:
    import fgcal

    robot = fgcal.load_robot(folder / "robot.yaml")
    return robot.fk(np.zeros(robot.n_joints))


def _load_ipa(folder: Path) -> Any:
    from fgcal.io.importers.ipa_ur10 import import_ipa_series

    out = import_ipa_series(folder / "Series_X", folder / "out", robot_path=REPO / "configs/robots/ur10.yaml")
    import fgcal

    return fgcal.load_dataset(out)


def _load_ical(folder: Path) -> Any:
    from fgcal.io.importers.ical_charuco import import_ical_charuco

    out = import_ical_charuco(folder / "src", folder / "out")
    import fgcal

    return fgcal.load_dataset(out)


def _load_ical_positioner(folder: Path) -> Any:
    from fgcal.io.importers.ical_positioner import import_ical_positioner

    out = import_ical_positioner(folder / "src", folder / "out")
    import fgcal

    return fgcal.load_dataset(out)


def corner_dataset_seed(workdir: Path, n_calibration: int = 12, n_validation: int = 4,
                        config: str = "paper_ur5_ram") -> Seed:
    """A small corner-level dataset simulated from configs/sim/<config>.yaml (folder ``seed-corners`` for the
    paper's UR5 + marker map, ``seed-<config>`` otherwise)."""
    from fgcal.sim.simulate import load_sim_config, simulate

    cfg = load_sim_config(REPO / "configs" / "sim" / f"{config}.yaml",
                          {"mode": "corners", "n_calibration": n_calibration, "n_validation": n_validation})
    folder = "seed-corners" if config == "paper_ur5_ram" else f"seed-{config}"
    out = simulate(cfg, workdir / folder, force=True)
    name = "dataset-corners" if config == "paper_ur5_ram" else f"dataset-{config.replace('_', '-')}"
    return Seed(name, _folder_files(out), _load_dataset_and_prepare)


#: board-target simulation configs used as extra dataset seeds when present (ChArUco / chessboard, eye-in-hand)
BOARD_CONFIGS = ("eye_in_hand_charuco", "eye_in_hand_chessboard")


def board_dataset_seeds(workdir: Path) -> list[Seed]:
    return [corner_dataset_seed(workdir, 8, 3, c) for c in BOARD_CONFIGS
            if (REPO / "configs" / "sim" / f"{c}.yaml").is_file()]


def image_dataset_seed(workdir: Path) -> Seed:
    """A tiny rendered dataset (3 + 1 images, camera given): the detection path (headers, cache, sizes)."""
    from fgcal.sim.simulate import load_sim_config, simulate

    cfg = load_sim_config(REPO / "configs/sim/paper_ur5_ram.yaml",
                          {"mode": "images", "n_calibration": 3, "n_validation": 1, "calibration_images": 0})
    out = simulate(cfg, workdir / "seed-images", force=True)
    return Seed("dataset-images", _folder_files(out, skip=(".fgcal-cache",)), _load_dataset_and_prepare)


def _load_result(folder: Path) -> Any:
    from fgcal.records.result import load_result

    return load_result(folder)


def _load_camera_file(folder: Path) -> Any:
    from fgcal.io.camera_file import load_camera_file

    return load_camera_file(folder / "camera.yaml")


def result_seed(workdir: Path, dataset: Path) -> Seed:
    """A result folder of the staged solve of ``dataset`` (robot.yaml, calibration.yaml, residuals.csv)."""
    import fgcal

    res = fgcal.solve(fgcal.load_dataset(dataset), "staged")
    out = res.save(workdir / "seed-result", force=True)
    return Seed("result", _folder_files(out), _load_result)


def camera_file_seeds() -> list[Seed]:
    """The OpenCV FileStorage and ROS camera_info forms of one camera (none if fgcal has no camera files)."""
    try:
        from fgcal.io.camera_file import camera_file_text
    except ImportError:
        return []
    from fgcal.vision.camera import Camera

    cam = Camera(1280, 720, 950.0, 948.0, 641.5, 359.0, np.array([0.05, -0.18, 0.0005, -0.0003, -0.0026]))
    return [Seed(f"camera-{fmt}", {"camera.yaml": camera_file_text(cam, fmt).encode()}, _load_camera_file)
            for fmt in ("opencv", "ros")]


def camera_xml_text(cam: Any) -> str:
    """An OpenCV FileStorage XML camera file (what OpenCV's calibration sample writes) of ``cam``."""
    def mat(name: str, rows: int, cols: int, values: np.ndarray) -> str:
        data = " ".join(repr(float(x)) for x in np.ravel(values))
        return (f'<{name} type_id="opencv-matrix">\n  <rows>{rows}</rows>\n  <cols>{cols}</cols>\n  <dt>d</dt>\n'
                f"  <data>{data}</data></{name}>\n")
    return ('<?xml version="1.0"?>\n<opencv_storage>\n'
            f"<image_width>{int(cam.width)}</image_width>\n<image_height>{int(cam.height)}</image_height>\n"
            + mat("camera_matrix", 3, 3, cam.K) + mat("distortion_coefficients", 1, len(cam.dist), cam.dist)
            + "</opencv_storage>\n")


def camera_xml_seed() -> Seed:
    """The OpenCV FileStorage XML form of the camera of :func:`camera_file_seeds`."""
    from fgcal.vision.camera import Camera

    cam = Camera(1280, 720, 950.0, 948.0, 641.5, 359.0, np.array([0.05, -0.18, 0.0005, -0.0003, -0.0026]))
    return Seed("camera-opencv-xml", {"camera.xml": camera_xml_text(cam).encode()},
                lambda folder: _load_camera_xml(folder))


def _load_camera_xml(folder: Path) -> Any:
    from fgcal.io.camera_file import load_camera_file

    return load_camera_file(folder / "camera.xml")


def run_command(argv: list[str], cwd: Path) -> Any:
    """An ``fgcal`` command as the CLI runs it, minus the printing: argparse (usage errors as fgcal errors),
    then the command, in the folder ``cwd`` (the case's own: a mutated ``--out`` such as ``nan`` is a relative
    path and must land there, not in the checkout); FgcalErrors propagate (the CLI would print them as its one
    line)."""
    import contextlib

    args = _parser().parse_args(argv)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.chdir(cwd):   # the summary is not the point
        return args.run(args)


_PARSER: list[Any] = []


def _parser() -> Any:
    """The CLI's parser, built once per process (building it costs ~0.1 s)."""
    if not _PARSER:
        from fgcal.cli.main import build_parser

        _PARSER.append(build_parser())
    return _PARSER[0]


def _argv(folder: Path) -> list[str]:
    """``argv.yaml`` of a command seed: a list of arguments, ``{dir}`` = the case folder, ``{result}`` = the
    fixed result folder; whatever the mutation left there becomes text, as a shell would pass it."""
    from fgcal.errors import InputError
    from fgcal.io.yamlio import read_yaml

    items = read_yaml(folder / "argv.yaml", InputError)
    if not isinstance(items, list):
        raise InputError(f"{folder / 'argv.yaml'}: the fuzz seed's argument list is not a list")
    return [("" if a is None else str(a)).replace("{dir}", str(folder)) for a in items]


def command_seeds(workdir: Path, result: Path) -> list[Seed]:
    """The command surfaces of issue 24 over a fixed result folder: ``fgcal export --format urdf --source-urdf``
    (the source URDF mutated, as XML), ``fgcal compensate --joints / --poses`` (CSV tables and the arguments
    mutated) and ``fgcal plan``'s arguments and cell (checked and loaded; the plan itself is left out: seconds
    per case)."""
    src = workdir / "seed-source.urdf"
    args = _parser().parse_args(["export", str(result), "--format", "urdf", "--out", str(src), "--approximate",
                                      "--force", "-q"])
    import contextlib

    with contextlib.redirect_stdout(io.StringIO()):
        args.run(args)
    sample = "q1,q2,q3,q4,q5,q6\n0,-1.5,1.5,0,1.5,0\n0.3,-1.2,1.1,0.2,1.4,0.1\n0.5,-1.7,1.9,-0.4,1.2,0.7\n"
    r = str(result)

    def export(folder: Path) -> Any:
        return run_command(["export", r, "--format", "urdf", "--source-urdf", str(folder / "source.urdf"),
                            "--robot-base-link", "base", "--sample", str(folder / "sample.csv"), "--approximate",
                            "--out", str(folder / "out.urdf"), "-q"], folder)

    def command(folder: Path) -> Any:
        return run_command([a.replace("{result}", r) for a in _argv(folder)], folder)

    def plan_arguments(folder: Path) -> Any:
        from fgcal.cli import cmd_plan
        from fgcal.cli.guards import check_bounds
        from fgcal.errors import InputError
        from fgcal.plan import load_cell

        args = _parser().parse_args(_argv(folder))
        check_bounds(args, cmd_plan.BOUNDS)
        if not args.cell:                         # what cmd_plan.run says first
            raise InputError("give a CELL (dataset folder or simulation config), or --check ROBOT")
        cell, hints = load_cell(args.cell)
        cmd_plan._program_options(args)
        return cmd_plan._box(args, cell, hints)

    def dump(argv: list[str]) -> bytes:
        return yaml.safe_dump(argv, sort_keys=False).encode()

    joints = sample
    poses = "x,y,z,qw,qx,qy,qz,q1,q2,q3,q4,q5,q6\n-0.4,-0.2,0.5,0,0.7071068,0.7071068,0,0,-1.5,1.5,0,1.5,0\n"
    sim = (REPO / "configs/sim/paper_ur5_ram.yaml").read_text().replace("../robots/", "")
    return [
        Seed("export-source-urdf", {"source.urdf": src.read_bytes(), "sample.csv": sample.encode()}, export),
        Seed("compensate-joints", {"argv.yaml": dump(["compensate", "{result}", "--joints", "{dir}/joints.csv",
                                                      "--out", "{dir}/out.csv", "--position-tol-mm", "1e-6",
                                                      "--singular-threshold-mm", "1", "-q"]),
                                   "joints.csv": joints.encode()}, command),
        Seed("compensate-poses", {"argv.yaml": dump(["compensate", "{result}", "--poses", "{dir}/poses.csv",
                                                     "--out", "{dir}/out.csv", "--rotation-tol-deg", "1e-7", "-q"]),
                                  "poses.csv": poses.encode()}, command),
        Seed("plan-arguments", {"argv.yaml": dump(["plan", "{dir}/sim.yaml", "-n", "8", "--candidates", "2000",
                                                   "--seed", "3", "--max-view-angle-deg", "50", "--min-markers", "2",
                                                   "--limits-deg=-90,90,-150,-30,30,150,-180,0,60,120,-90,90",
                                                   "--margin-px", "10", "--pixel-sigma", "0.3", "--out",
                                                   "{dir}/plan"]),
                                "sim.yaml": sim.encode(),
                                "ur5.yaml": (REPO / "configs/robots/ur5.yaml").read_bytes()}, plan_arguments),
    ]


def _load_sim_config(folder: Path) -> Any:
    from fgcal.sim.simulate import load_sim_config

    return load_sim_config(folder / "sim.yaml")


def sim_config_seeds() -> list[Seed]:
    """Every simulation config in configs/sim/, with the robot files it names next to it."""
    import re

    seeds = []
    for c in sorted((REPO / "configs" / "sim").glob("*.yaml")):
        text = c.read_text().replace("../robots/", "")
        files = {"sim.yaml": text.encode()}
        for r in set(re.findall(r"robot: (\S+\.yaml)", text)):
            if (REPO / "configs" / "robots" / r).is_file():
                files[r] = (REPO / "configs" / "robots" / r).read_bytes()
        seeds.append(Seed(f"sim-{c.stem}", files, _load_sim_config))
    return seeds


def robot_seeds() -> list[Seed]:
    """Every robot file in configs/robots/, and each URDF of tests/data behind a robot file."""
    seeds = [Seed(f"robot-{p.stem}", {"robot.yaml": p.read_bytes()}, _load_robot_file)
             for p in sorted((REPO / "configs/robots").glob("*.yaml"))]
    chains = {"test_arm.urdf": ("base_link", "tool0"), "abb_irb120_dims.urdf": ("base_link", "tool0")}
    for name, (base, tool) in chains.items():
        robot = f"format: fgcal-robot/1\nname: arm\nurdf: arm.urdf\nbase_link: {base}\ntool_link: {tool}\n"
        seeds.append(Seed(f"urdf-{Path(name).stem}", {"robot.yaml": robot.encode(),
                                                      "arm.urdf": (REPO / "tests/data" / name).read_bytes()},
                          _load_robot_file))
    return seeds


def importer_seeds() -> list[Seed]:
    """Small copies of the shared IPA UR10 series, ROS-I ChArUco set and positioner data (none when absent)."""
    seeds = []
    ipa = SHARED / "ipa-ur10-lasertracker" / "Series_B"
    if ipa.is_dir():
        csv_path = next(ipa.glob("measurements*.csv"))
        head = b"\n".join(csv_path.read_bytes().splitlines()[:25]) + b"\n"
        trafo = (ipa / "Trafo_TM_F_init.txt").read_bytes()
        seeds.append(Seed("import-ipa-ur10", {f"Series_X/{csv_path.name}": head, "Series_X/Trafo_TM_F_init.txt": trafo},
                          _load_ipa))
    ical = SHARED / "ical-charuco-static" / "test_set_charuco"
    if ical.is_dir():
        import cv2

        png = cv2.imencode(".png", np.full((120, 160), 128, np.uint8))[1].tobytes()
        cal = yaml.safe_load((ical / "cal_data.yaml").read_text())
        cal["data"] = cal["data"][:3]
        files = {"src/cal_data.yaml": yaml.safe_dump(cal, sort_keys=False).encode()}
        for e in cal["data"]:
            files[f"src/{e['pose']}"] = (ical / e["pose"]).read_bytes()
            files[f"src/{e['image']}"] = png
        seeds.append(Seed("import-ical-charuco", files, _load_ical))
    positioner = SHARED / "ical-charuco-static" / "kinematic_calibration"
    if positioner.is_dir():
        measurements = yaml.safe_load((positioner / "measurements.yaml").read_text())
        head = dict(list(measurements.items())[:6])
        seeds.append(Seed("import-ical-positioner", {
            "src/measurements.yaml": yaml.safe_dump(head, sort_keys=False).encode(),
            "src/pose_initial_guesses.yaml": (positioner / "pose_initial_guesses.yaml").read_bytes()},
            _load_ical_positioner))
    return seeds


# ---------------------------------------------------------------------------------------------------------
# mutations

HOSTILE_VALUES: list[Any] = [
    "abc", "", None, True, -3, 60, 0, -0.0, 1280.7, 1e300, -1e300, float("nan"), float("inf"), 2**63, 10**40,
    40000, [], {}, [1], [1, 2, 3, 4, 5], [[1, 2], [3]], {"a": 1}, "../dataset.yaml", "/etc/passwd",
    "a\x00b", "line1\nline2", "DICT_4X4_50", "DICT_NOPE", "1e300", "nan", "\u2028", "é" * 3, 12345678901234567890,
    [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]], [0.5, 0.5, 0.5, 0.5], [1, 0, 0],
    ["charuco"], ["marker-map"], "validation", 100000000, 1e8, -1, "1e8", "-1", "nan", "inf", "--help-not", "-",
]
HOSTILE_CELLS = ["", "abc", "nan", "inf", "-inf", "1e300", "-3", "60", "1280.7", "0", "1e-320", "../dataset.yaml",
                 "/etc/passwd", "a\x00b", "x" * 100_000, '"unterminated', "1,5", " 1 ", "0x10", "1_000",
                 "images/../../dataset.yaml", "9" * 5000, "\u2028", "é", "validation", "calibration", "101",
                 "-1e300"]
RAW_INSERTS = [b"\x00", b"\n", b"\xff\xfe", b"\xc3", b"&a ", b"*a", b"[", b"{", b": ", b"- ", b"!!python/object ",
               b"\t", b"'", b'"', b"%YAML 1.1\n", b"---\n", b"<", b"<!ENTITY x 'y'>", b";", b",", b"\r"]
_SENTINEL = "__FUZZ_RAW_{}__"
RAW_VALUES = {
    "alias-bomb": "[" + ", ".join([f"&l0 [{', '.join(['0'] * 9)}]"] +
                                 [f"&l{k} [{', '.join([f'*l{k - 1}'] * 9)}]" for k in range(1, 9)]) + "]",
    "deep-nesting": "[" * 5000 + "]" * 5000,
    "huge-int": "9" * 5000,
    "self-alias": "&s [1, *s]",
    "long-list": "[" + ", ".join(["1"] * 200_000) + "]",
}


def _yaml_paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _yaml_paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:20]):
            out += _yaml_paths(v, (*prefix, i))
    return out


def _set(obj: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    parent = obj
    for p in path[:-1]:
        parent = parent[p]
    parent[path[-1]] = value
    return obj


def _mutate_yaml(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    header = b""
    if data.startswith(b"%YAML:"):              # OpenCV FileStorage: keep its directive, drop its tags
        header, _, data = data.partition(b"---\n")
        header += b"---\n"
        data = data.replace(b"!!opencv-matrix", b"")
    try:
        tree = yaml.safe_load(data.decode("utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError):
        return _mutate_bytes(data, rng)
    paths = _yaml_paths(tree)
    path = paths[rng.integers(len(paths))]
    tree = copy.deepcopy(tree)
    op = rng.integers(6)
    raw = None
    if op == 0 and path:                         # delete a key / item
        parent = tree
        for p in path[:-1]:
            parent = parent[p]
        del parent[path[-1]]
        what = f"delete {path}"
    elif op == 1 and isinstance(_get(tree, path), dict):   # an unknown key
        _get(tree, path)["fuzz_unknown_key"] = 1
        what = f"unknown key at {path}"
    elif op == 2:                                # a raw YAML construct (bomb, nesting, huge int, ...)
        raw = list(RAW_VALUES)[rng.integers(len(RAW_VALUES))]
        tree = _set(tree, path, _SENTINEL.format(0))
        what = f"{raw} at {path}"
    elif op == 3 and isinstance(_get(tree, path), int | float) and not isinstance(_get(tree, path), bool):
        v = _get(tree, path)                     # a nearby wrong number
        tree = _set(tree, path, [v * 2, -v, v + 0.5, v * 1e6, str(v)][rng.integers(5)])
        what = f"number changed at {path}"
    else:                                        # a hostile value
        v = HOSTILE_VALUES[rng.integers(len(HOSTILE_VALUES))]
        tree = _set(tree, path, copy.deepcopy(v))
        what = f"{v!r:.40} at {path}"
    text = yaml.safe_dump(tree, sort_keys=False, allow_unicode=False, width=10_000)
    if raw is not None:
        text = text.replace(_SENTINEL.format(0), RAW_VALUES[raw])
    return header + text.encode("utf-8"), what


def _get(tree: Any, path: tuple) -> Any:
    for p in path:
        tree = tree[p]
    return tree


def _mutate_csv(data: bytes, rng: np.random.Generator, delimiter: str = ",") -> tuple[bytes, str]:
    try:
        rows = list(csv.reader(io.StringIO(data.decode("utf-8-sig")), delimiter=delimiter))
    except (UnicodeDecodeError, csv.Error):
        return _mutate_bytes(data, rng)
    if not rows:
        return _mutate_bytes(data, rng)
    op = rng.integers(7)
    r = int(rng.integers(len(rows)))
    if op == 6 and rows[0]:                      # one column the same in every data row
        c = int(rng.integers(len(rows[0])))
        cell = ["validation", "calibration", "", "0", "1e300"][rng.integers(5)]
        rows = [rows[0]] + [row[:c] + [cell] + row[c + 1:] for row in rows[1:]]
        return _csv_bytes(rows, delimiter), f"column {c + 1} all {cell!r}"
    if op <= 2 and rows[r]:                      # one hostile cell (most common)
        c = int(rng.integers(len(rows[r])))
        cell = HOSTILE_CELLS[rng.integers(len(HOSTILE_CELLS))]
        rows[r][c] = cell
        what = f"cell {r + 1}:{c + 1} = {cell!r:.30}"
    elif op == 3:                                # drop a column
        c = int(rng.integers(max(len(rows[0]), 1)))
        rows = [row[:c] + row[c + 1:] for row in rows]
        what = f"drop column {c + 1}"
    elif op == 4:                                # duplicate or drop a row
        rows = rows[:r] + rows[r:r + 1] * int(rng.integers(0, 3)) + rows[r + 1:]
        what = f"row {r + 1} repeated or dropped"
    else:                                        # rename a header cell
        c = int(rng.integers(max(len(rows[0]), 1)))
        if rows[0]:
            rows[0][c] = ["q7", "q1", "image", "pose_id", "", "split", "x", "meas_x"][rng.integers(8)]
        what = f"header {c + 1} renamed"
    return _csv_bytes(rows, delimiter), what


def _csv_bytes(rows: list[list[str]], delimiter: str) -> bytes:
    out = io.StringIO()
    csv.writer(out, delimiter=delimiter, lineterminator="\n").writerows(rows)
    return out.getvalue().encode("utf-8")


def _mutate_bytes(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    b = bytearray(data)
    op = rng.integers(6)
    if op == 0 and b:
        for _ in range(int(rng.integers(1, 8))):
            b[rng.integers(len(b))] = int(rng.integers(256))
        return bytes(b), "random bytes"
    if op == 1:
        ins = RAW_INSERTS[rng.integers(len(RAW_INSERTS))]
        k = int(rng.integers(len(b) + 1))
        return bytes(b[:k] + ins + b[k:]), f"insert {ins!r}"
    if op == 2:
        return bytes(b[: int(rng.integers(len(b) + 1))]), "truncated"
    if op == 3:
        enc = ["latin-1", "utf-16", "utf-32", "cp1252"][rng.integers(4)]
        try:
            return data.decode("utf-8").encode(enc, errors="replace") + "é".encode(enc), f"re-encoded {enc}"
        except UnicodeDecodeError:
            return bytes(b[::-1]), "reversed"
    if op == 4:
        return bytes(rng.integers(0, 256, int(rng.integers(1, 4096)), dtype=np.uint8)), "binary junk"
    k = int(rng.integers(len(b) + 1))
    return bytes(b[:k] + b[k:k + 400] * 3 + b[k:]), "duplicated slice"


HOSTILE_XML_TEXT = ["", "abc", "nan", "inf", "1e300", "-3", "0", "0 0 0", " ".join(["1"] * 5000), "1.5", "&x;",
                    "]]>", "\x00", "9" * 400, "-1e-320", "1 2 3 4 5 6 7 8", "1 2 3 4 5 6 7 8 9 10"]


def _mutate_xml(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """An XML element's text or attribute value hostile, an element deleted / repeated / nested deeply, or a
    cycle / duplicate added to a URDF's joints."""
    import re

    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return _mutate_bytes(data, rng)
    op = int(rng.integers(6))
    if op <= 1:                                   # an element's text or an attribute value
        spans = [m.span(1) for m in re.finditer(r">([^<]*)<", text)] if op == 0 else \
            [m.span(1) for m in re.finditer(r'="([^"]*)"', text)]
        if spans:
            a, b = spans[int(rng.integers(len(spans)))]
            v = HOSTILE_XML_TEXT[int(rng.integers(len(HOSTILE_XML_TEXT)))]
            v = v if op == 0 else v.replace('"', "")
            return (text[:a] + v + text[b:]).encode(), f"{'text' if op == 0 else 'attribute'} -> {v[:30]!r}"
    elements = list(re.finditer(r"<(\w+)[^<>]*/>|<(\w+)[^<>]*>[^<]*</\2>", text))
    if elements and op in (2, 3):                 # delete or repeat an element
        m = elements[int(rng.integers(len(elements)))]
        rep = "" if op == 2 else m.group(0) * int(rng.integers(2, 5))
        what = "deleted" if op == 2 else "repeated"
        return (text[:m.start()] + rep + text[m.end():]).encode(), f"element {m.group(0)[:30]!r} {what}"
    if op == 4:                                   # deep nesting
        depth = int(rng.choice([70, 1000, 100_000]))
        k = text.rfind("</")
        return (text[:k] + "<a>" * depth + "</a>" * depth + text[k:]).encode(), f"nested {depth} deep"
    names = re.findall(r'<link name="([^"]+)"', text)    # a URDF cycle through two existing links
    if len(names) >= 2 and "</robot>" in text:
        a, b = (names[int(i)] for i in rng.choice(len(names), 2, replace=False))
        extra = (f'<joint name="fz1" type="fixed"><parent link="{a}"/><child link="{b}"/></joint>'
                 f'<joint name="fz2" type="fixed"><parent link="{b}"/><child link="{a}"/></joint>')
        return text.replace("</robot>", extra + "</robot>").encode(), f"cycle {a} <-> {b}"
    return _mutate_bytes(data, rng)


def _png_header(width: int, height: int) -> bytes:
    """A tiny PNG whose header declares width x height (a decompression bomb, or the wrong size)."""
    import struct
    import zlib

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\x00" * min(width + 1, 1 << 16) * 4)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def mutate(seed: Seed, rng: np.random.Generator) -> tuple[dict[str, bytes | None], str]:
    """A mutated copy of ``seed.files`` (``None``: make that path a folder) and a description."""
    files: dict[str, bytes | None] = dict(seed.files)
    names = sorted(files)
    name = names[rng.integers(len(names))]
    data = files[name]
    op = rng.integers(20)
    if op == 0:
        del files[name]
        return files, f"{name}: deleted"
    if op == 1:
        files[name] = None
        return files, f"{name}: replaced by a folder"
    if name.endswith((".png", ".jpg")):
        choice = int(rng.integers(4))
        if choice == 0:
            files[name] = _png_header(30000, 30000)
            return files, f"{name}: 30000x30000 header"
        if choice == 1:
            files[name] = _png_header(640, 480)
            return files, f"{name}: 640x480 image"
        files[name], what = _mutate_bytes(data, rng)
        return files, f"{name}: {what}"
    if op <= 4:
        files[name], what = _mutate_bytes(data, rng)
    elif name.endswith((".xml", ".urdf")):
        files[name], what = _mutate_xml(data, rng)
    elif name.endswith((".yaml", ".yml")):
        files[name], what = _mutate_yaml(data, rng)
    elif name.endswith((".csv", ".txt")):
        files[name], what = _mutate_csv(data, rng, ";" if "Series_X" in name else ("\t" if name.endswith(".txt")
                                                                                    else ","))
    else:
        files[name], what = _mutate_bytes(data, rng)
    return files, f"{name}: {what}"


# ---------------------------------------------------------------------------------------------------------
# running

class CaseTimeout(BaseException):
    """Raised by the alarm when a case runs over its time limit (BaseException: loaders cannot swallow it)."""


def _on_alarm(signum: int, frame: Any) -> None:
    raise CaseTimeout()


def write_case(files: dict[str, bytes | None], folder: Path) -> None:
    for rel, data in files.items():
        p = folder / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if data is None:
            p.mkdir(exist_ok=True)
        else:
            p.write_bytes(data)


def _given_arguments(files: dict[str, bytes | None]) -> list[str]:
    """A command seed's arguments (options and the values given, ``--out``, ``argument COMMAND``, ...): what an
    error about the command line names instead of a file."""
    if not files.get("argv.yaml"):
        return []
    try:
        items = yaml.safe_load(files["argv.yaml"])
    except Exception:  # noqa: BLE001 - a mutated list: only the option names then
        items = []
    given = [str(a) for a in items if a is not None and len(str(a)) >= 2] if isinstance(items, list) else []
    return [*given, "argument", "--"]


def run_case(seed: Seed, files: dict[str, bytes | None], what: str, workdir: Path,
             time_limit_s: float = 5.0) -> Outcome:
    """Write the case into a fresh folder under ``workdir``, run the seed's loader, classify the outcome."""
    from fgcal.errors import FgcalError

    folder = Path(tempfile.mkdtemp(prefix="case-", dir=workdir))
    write_case(files, folder)
    old = signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, time_limit_s)
    t0 = time.perf_counter()
    import warnings

    caught = warnings.catch_warnings(record=True)   # the filters stay: the suite's error::RuntimeWarning is a crash
    raised = caught.__enter__()
    try:
        seed.load(folder)
        outcome = Outcome("ok", seed.name, what, 0.0)
    except CaseTimeout:
        outcome = Outcome("hang", seed.name, what, 0.0, f"over {time_limit_s} s")
    except FgcalError as exc:
        msg = str(exc)
        kind = "multiline" if len(msg.splitlines()) > 1 else "fgcal"
        named = (str(folder) in msg or any(Path(n).name in msg for n in files) or "line" in msg
                 or any(a in msg for a in _given_arguments(files)))
        outcome = Outcome(kind, seed.name, what, 0.0, msg, named)
    except Exception as exc:  # noqa: BLE001 - the point: anything else is a finding
        tb = traceback.extract_tb(exc.__traceback__)
        where = next((f"{Path(f.filename).name}:{f.lineno} {f.name}" for f in reversed(tb)
                      if "/fgcal/" in f.filename), "?")
        outcome = Outcome("crash", seed.name, what, 0.0, f"{type(exc).__name__} at {where}: {str(exc)[:200]}")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        caught.__exit__(None, None, None)
    outcome.warnings = sorted({f"{Path(w.filename).name}:{w.lineno} {w.category.__name__}: {w.message}"
                               for w in raised})
    outcome.seconds = time.perf_counter() - t0
    shutil.rmtree(folder, ignore_errors=True)
    return outcome


def fuzz(seeds: list[Seed], n_cases: int, seed: int, workdir: Path, time_limit_s: float = 5.0,
         on_case: Callable[[int, Outcome], None] | None = None) -> Tally:
    """``n_cases`` seeded mutations spread evenly over ``seeds``; every outcome tallied."""
    rng = np.random.default_rng(seed)
    tally = Tally()
    for k in range(n_cases):
        s = seeds[k % len(seeds)]
        files, what = mutate(s, rng)
        o = run_case(s, files, what, workdir, time_limit_s)
        tally.add(o)
        if on_case is not None:
            on_case(k, o)
    return tally


def make_seeds(workdir: Path, images: bool = True) -> list[Seed]:
    """All seeds: the corner-level dataset, (optionally) a tiny image dataset, robots, URDFs, importers."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    corners = corner_dataset_seed(workdir)
    result = result_seed(workdir, workdir / "seed-corners")
    seeds = [corners, result, *board_dataset_seeds(workdir)]
    if images:
        seeds.append(image_dataset_seed(workdir))
    return (seeds + robot_seeds() + importer_seeds() + camera_file_seeds() + [camera_xml_seed()] + sim_config_seeds()
            + command_seeds(workdir, workdir / "seed-result"))
