"""CLI smoke tests over the whole pipeline: simulate -> detect -> solve -> report, target, import, demo."""

import subprocess
import sys

import pytest
import yaml

from fgcal.cli.main import main
from tests.conftest import REPO

CONFIG = str(REPO / "configs" / "sim" / "paper_ur5_ram.yaml")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "rendered"
    assert main(["simulate", CONFIG, "--out", str(out), "--n-calibration", "10", "--n-validation", "4",
                 "--workers", "2", "-q"]) == 0
    return out


def test_every_subcommand_has_help(capsys):
    for cmd in ("demo", "simulate", "target", "import", "detect", "solve", "compare", "report", "paper-sim",
                "robot"):
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        assert "usage: fgcal" in capsys.readouterr().out


def test_simulate_detect_solve_on_rendered_images(rendered, tmp_path, capsys, quick_figures):
    assert (rendered / "images").is_dir() and len(list((rendered / "calibration").glob("*.png"))) == 20
    assert main(["detect", str(rendered), "--against-truth", "--workers", "2"]) == 0
    out = capsys.readouterr().out
    assert "corner error vs truth" in out and "scale bias" in out
    assert main(["detect", str(rendered)]) == 0
    assert "taken from the cache" in capsys.readouterr().out
    res = tmp_path / "res"
    rc = main(["solve", str(rendered), "--method", "graph", "--out", str(res)])
    assert rc == 0, capsys.readouterr().err
    assert "validation vs truth" in capsys.readouterr().out
    assert (res / "robot.yaml").is_file() and (res / "calibration.yaml").is_file()
    assert main(["solve", str(rendered), "--method", "staged", "--out", str(res)]) == 1
    assert "exists; pass --force" in capsys.readouterr().err
    assert main(["solve", str(rendered), "--method", "staged", "--out", str(res), "--force", "-q"]) == 0
    assert main(["report", str(res), "--out", str(tmp_path / "rep")]) == 0


def test_solve_reports_non_convergence_with_exit_2(rendered, tmp_path, capsys):
    rc = main(["solve", str(rendered), "--out", str(tmp_path / "r"), "--max-iterations", "1"])
    assert rc == 2
    assert "not converged (max_iterations)" in capsys.readouterr().err


def test_verbose_shows_the_library_diagnostics(tmp_path, capsys):
    ds = tmp_path / "ds"
    assert main(["simulate", CONFIG, "--out", str(ds), "--mode", "corners", "--n-calibration", "8",
                 "--n-validation", "2", "-q"]) == 0
    capsys.readouterr()
    assert main(["solve", str(ds), "--method", "staged", "--out", str(tmp_path / "a"), "-q"]) in (0, 2)
    assert "fgcal: INFO" not in capsys.readouterr().err
    assert main(["solve", str(ds), "--method", "staged", "--out", str(tmp_path / "b"), "-v"]) in (0, 2)
    err = capsys.readouterr().err
    assert "fgcal: INFO fgcal.solvers.core.inputs:" in err
    assert "fgcal: INFO fgcal.solvers.pipeline: solving staged" in err


def test_an_option_that_does_not_apply_is_an_error_not_ignored(rendered, tmp_path, capsys):
    assert main(["solve", str(rendered), "--method", "staged", "--loss", "cauchy", "--out", str(tmp_path / "r")]) == 1
    assert "['loss'] apply to the graph only" in capsys.readouterr().err


def test_bad_inputs_exit_1_with_one_line(tmp_path, capsys):
    for argv in (["solve", str(tmp_path / "missing"), "--out", str(tmp_path / "o")],
                 ["simulate", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "o")],
                 ["detect", str(tmp_path)],
                 ["import", "ical-charuco", str(tmp_path), "--out", str(tmp_path / "o")]):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("fgcal ")


def test_target_writes_print_files(tmp_path, capsys):
    assert main(["target", "cube", "--out", str(tmp_path / "t"), "--marker-length", "0.04",
                 "--edge-length", "0.05"]) == 0
    assert (tmp_path / "t" / "target.yaml").is_file() and len(list((tmp_path / "t").glob("*.png"))) == 5
    assert main(["target", "cube", "--out", str(tmp_path / "t")]) == 1


def test_import_and_solve_real_charuco_set(shared_datasets, tmp_path, capsys):
    src = shared_datasets / "ical-charuco-static" / "test_set_charuco"
    ds = tmp_path / "ical"
    assert main(["import", "ical-charuco", str(src), "--out", str(ds)]) == 0
    # the set's own intrinsics (pinhole, no distortion) are refuted by its images: the staged pipeline, which
    # keeps them, is NOT TRUSTED (exit 2, the reason on stderr); the graph refines them (its default), but
    # refined from hand-eye images alone they leave the hand-eye less accurate: NOT TRUSTED too, naming the camera
    assert main(["solve", str(ds), "--method", "staged", "--out", str(tmp_path / "staged"), "--refine",
                 "subpix"]) == 2
    assert "refute the declared camera" in capsys.readouterr().err
    assert main(["solve", str(ds), "--method", "graph", "--out", str(tmp_path / "graph"), "--refine",
                 "subpix"]) == 2
    assert "refute the camera of dataset.yaml" in capsys.readouterr().err
    import fgcal

    g = fgcal.load_result(tmp_path / "graph")
    assert g.robot is None and g.converged
    assert g.metrics["reprojection_rms_px"] < 3.0
    # no split column: 30 % of the images are held out (seed 0) and scored
    assert g.metrics["n_images"] + g.metrics["validation"]["n_images"] >= 14 and g.metrics["n_validation"] == 5
    # the source states no tool-pose accuracy: the graph chose the tool-pose prior by CV on the calibration images
    cv = g.metrics["tool_pose_prior_cv"]
    assert g.options["tool_pose_prior"] == "cv" and g.options["tool_sigma_m"] == cv["chosen_sigma"]
    # the source's intrinsics have no distortion: cross-validation on the calibration images chose to refine
    # them, and the held-out images agree (the declared camera is much worse on them)
    assert {c["what"]: c["chosen"] for c in g.metrics["choices"]}["intrinsics"] == "refined intrinsics"
    # the declared camera at the tool-pose prior the CV chose above (declared now: no second CV)
    meta = yaml.safe_load((ds / "dataset.yaml").read_text())
    sigma = float(g.options["tool_sigma_m"])
    meta["noise"] = {**meta.get("noise", {}), "tool_sigma_m": sigma, "tool_sigma_rad": sigma}
    (ds / "dataset.yaml").write_text(yaml.safe_dump(meta))
    assert main(["solve", str(ds), "--out", str(tmp_path / "gk"), "--refine", "subpix", "--fixed-intrinsics",
                 "--tool-pose-prior", "declared"]) == 0
    gk = fgcal.load_result(tmp_path / "gk")
    assert gk.metrics["reprojection_rms_px"] > g.metrics["reprojection_rms_px"]
    assert (g.metrics["validation"]["reprojection_rms_px"]
            < 0.8 * gk.metrics["validation"]["reprojection_rms_px"])


def test_import_and_solve_tracker_series(shared_datasets, tmp_path, capsys):
    ds = tmp_path / "ur10"
    assert main(["import", "ipa-ur10", str(shared_datasets / "ipa-ur10-lasertracker" / "Series_D"),
                 "--out", str(ds)]) == 0
    assert main(["solve", str(ds), "--method", "graph", "--out", str(tmp_path / "g")]) == 0
    out = capsys.readouterr().out
    assert "validation ΔP mean" in out
    import fgcal

    v = fgcal.load_result(tmp_path / "g").metrics["validation"]
    assert v["position_mean_mm"] < 0.6


def test_demo_on_a_prepared_dataset(tmp_path, capsys):
    ds = tmp_path / "demo-ds"
    assert main(["simulate", CONFIG, "--out", str(ds), "--mode", "corners", "--n-calibration", "12",
                 "--n-validation", "4", "-q"]) == 0
    # the default --workers (2): the comparison's solves run on a LocalCluster, as in `make demo`
    rc = main(["demo", "--dataset", str(ds), "--out", str(tmp_path / "rep"), "-q"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "Table 1" in out and "report:" in out and (tmp_path / "rep" / "report.html").is_file()


def test_console_script_entry_point():
    proc = subprocess.run([sys.executable, "-m", "fgcal.cli.main", "--version"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.startswith("fgcal ")


def test_missing_and_unreadable_images_are_skipped_and_counted(rendered, tmp_path, capsys):
    import shutil

    import fgcal

    ds = tmp_path / "broken"
    shutil.copytree(rendered, ds, ignore=shutil.ignore_patterns(".fgcal-cache"))
    images = sorted((ds / "images").glob("*.png"))
    images[0].unlink()
    images[1].write_bytes(b"not a png")
    res = fgcal.solve(fgcal.load_dataset(ds), "staged")
    reasons = dict(res.skipped)
    assert reasons[images[0].name] == "image file missing"
    assert "no marker" in reasons[images[1].name] or "unreadable" in reasons[images[1].name]
    assert res.metrics["n_images_skipped"] >= 2 and res.converged
    assert main(["solve", str(ds), "--corner-refine", "subpix", "--method", "staged", "--out",
                 str(tmp_path / "r")]) == 0


def test_declared_image_gamma_reaches_the_detector(rendered, monkeypatch):
    from dataclasses import replace

    import fgcal
    import fgcal.vision.detect as detect
    from fgcal.solvers.core.inputs import detection_stage

    class Seen(Exception):
        pass

    def fake(paths, dictionary, *a, settings=None, **k):
        raise Seen(settings)
    monkeypatch.setattr(detect, "detect_images", fake)
    with pytest.raises(Seen) as exc:
        detection_stage(replace(fgcal.load_dataset(rendered), image_gamma=2.2), cache=False)
    settings = exc.value.args[0]
    assert settings.image_gamma == 2.2 and settings.edge_options().response == "gamma"
