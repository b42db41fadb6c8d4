"""Tracker comparison reports: synthetic UR10 tracker dataset, the real IPA Series B, CLI interrupt (exit 130)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from fgcal.cli.main import main  # noqa: E402
from fgcal.experiments.tracker import compare_tracker, tracker_split  # noqa: E402
from fgcal.io.dataset import load_dataset  # noqa: E402
from fgcal.records.comparison import TrackerComparison  # noqa: E402
from fgcal.report import write_report  # noqa: E402
from fgcal.report.figures import TRACKER_FIGURES  # noqa: E402
from fgcal.solvers.pipeline import solve_measurements  # noqa: E402
from tests.tracker_sets import tracker_set  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
UR10 = ROOT / "configs" / "robots" / "ur10.yaml"
SERIES_B = ROOT.parent / "shared" / "datasets" / "ipa-ur10-lasertracker" / "Series_B"


def make_tracker_dataset(folder: Path, m: int = 160, seed: int = 4, repeats: int = 10) -> Path:
    """A perturbed UR10 measured by a tracker (0.01 mm / 0.003° noise); ``repeats`` configurations twice."""
    return tracker_set(folder, m, seed, repeats).path


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> Path:
    return make_tracker_dataset(tmp_path_factory.mktemp("tracker") / "ds")


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    """A 60-configuration set for the CLI tests: they test the command's wiring (output, exit codes, the interrupt),
    which does not need the 160 configurations whose numbers test_synthetic_tracker_report checks (each compare on
    those cost ~10 s of CPU). Those tests and the real Series B report build their figures without drawing them
    (tests.conftest.quick_figures: 3/4 of a compare's CPU here); test_synthetic_tracker_report draws every one."""
    return make_tracker_dataset(tmp_path_factory.mktemp("tracker-small") / "ds", m=60, repeats=5)


@pytest.fixture(scope="module")
def report(synthetic, tmp_path_factory):
    ds = load_dataset(synthetic)
    comp = compare_tracker(ds, learning_curve_sizes=(10, 30), info={"dataset": str(ds.root)})
    out = write_report(comp, tmp_path_factory.mktemp("rep") / "report")
    return ds, comp, out


def _check_structure(out: Path, comp: TrackerComparison) -> None:
    """Every figure written and embedded, every table filled, no NaN in the HTML / Markdown, summary.json loads."""
    html = (out / "report.html").read_text(encoding="utf-8")
    md = (out / "report.md").read_text(encoding="utf-8")
    figs = sorted(p.stem for p in (out / "figures").glob("*.png"))
    assert figs == sorted(TRACKER_FIGURES)                           # reprojection has no place here
    for key in figs:
        assert re.search(rf'data-figure="{key}" src="data:image/png;base64,[A-Za-z0-9+/=]{{1000,}}"', html), key
        assert f"figures/{key}.png" in md
    for key in ("status", "accuracy", "per_axis", "error_percentiles", "parameters", "identifiability", "frames",
                "timings", "overview", "error_histogram", "validation_poses", "correlation_graph", "convergence",
                "singular_values"):
        lines = (out / "data" / f"{key}.csv").read_text(encoding="utf-8").splitlines()
        assert len(lines) >= 2, key
    assert not (out / "data" / "reprojection.csv").exists()
    assert not (out / "data" / "reprojection_histogram.csv").exists()
    for table in re.findall(r'<table data-table="([a-z_]+)">(.*?)</table>', html, re.S):
        assert "<td" in table[1], table[0]
    text = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", html)
    assert not re.search(r"\bnan\b", text, re.I) and not re.search(r"\bnan\b", md, re.I)
    for csv_file in (out / "data").glob("*.csv"):
        assert not re.search(r"\bnan\b", csv_file.read_text(encoding="utf-8"), re.I), csv_file.name
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["kind"] == "tracker" and set(summary["runs"]) == set(comp.methods)
    for m in comp.methods:
        assert (out / "results" / m / "calibration.yaml").is_file()


def test_synthetic_tracker_report(report):
    ds, comp, out = report
    assert comp.converged and comp.methods == ["staged", "graph"]
    _check_structure(out, comp)
    nominal = comp.runs["graph"].accuracy["nominal"]
    for m, run in comp.runs.items():
        a = run.accuracy["tracker"]
        assert all(math.isfinite(v) for k, v in a.items() if isinstance(v, float)), m
        assert a["position_mean_mm"] < 0.3 * nominal["position_mean_mm"], m          # both beat the nominal model
        assert a["orientation_mean_deg"] < nominal["orientation_mean_deg"], m
        assert a["position_mean_mm"] < 0.05, m                                       # noise: 0.01 mm per axis
    # the numbers are those of solve_measurements on the same split (seed 0 by configuration)
    ref = solve_measurements(ds, "graph")
    g = comp.runs["graph"].accuracy["tracker"]
    for k in ("n", "position_mean_mm", "position_rms_mm", "position_max_mm", "orientation_mean_deg"):
        assert g[k] == pytest.approx(ref.metrics["validation"][k], rel=1e-6, abs=1e-9), k
    # the repeated configurations stay on one side of the split, and give a repeatability table
    cal = tracker_split(ds)
    for pid in np.unique(ds.samples.pose_id):
        assert len(set(cal[ds.samples.pose_id == pid])) == 1
    assert len(comp.repeatability) == 10 and all(x.position_mm < 0.1 for x in comp.repeatability)
    lc = comp.learning_curve
    assert lc is not None and lc.reference == "tracker" and lc.sizes[:2] == [10, 30] and len(lc.sizes) == 3
    for m in comp.methods:
        xs, ys = lc.series(m, "position_mean_mm")
        assert len(xs) == 3 and np.isfinite(ys).all()
        assert ys[-1] == pytest.approx(comp.runs[m].accuracy["tracker"]["position_mean_mm"])   # full set reused


def _without_times(d):  # noqa: ANN001, ANN202 - summary.json without its run times
    if isinstance(d, dict):
        return {k: _without_times(v) for k, v in d.items() if not (k.endswith("_s") or k.startswith("timings"))}
    return [_without_times(x) for x in d] if isinstance(d, list) else d


def test_cli_compare_tracker_runs_its_learning_curve_on_the_workers(small, tmp_path, capsys, quick_figures,
                                                                      monkeypatch):
    """``--workers 2`` on a tracker dataset: the learning-curve points on a LocalCluster (before 2026-12-25 the
    option started a fork server and ran every solve in the command), the same report as one worker."""
    summaries = []
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        assert main(["compare", str(small), "--out", str(out), "--sizes", "10,20", "--workers", str(w)]) == 0
        err = capsys.readouterr().err
        assert ("2 of 2 learning curve tasks done on 2 workers" in err) == (w == 2), err
        summaries.append(_without_times(json.loads((out / "summary.json").read_text(encoding="utf-8"))))
    assert summaries[0] == summaries[1] and len(summaries[0]["learning_curve"]["rows"]) >= 4
    # without a learning curve nothing would run on a cluster: none is started
    from fgcal.solvers.core import parallel

    def no_cluster(*_a, **_k):
        raise AssertionError("a cluster was started for a tracker compare without a learning curve")
    monkeypatch.setattr(parallel, "cluster", no_cluster)
    assert main(["compare", str(small), "--out", str(tmp_path / "no-lc"), "--no-learning-curve", "--workers", "2"]) == 0


def test_cli_compare_tracker(small, tmp_path, capsys, quick_figures):
    out = tmp_path / "cli-report"
    assert main(["compare", str(small), "--out", str(out), "--no-learning-curve", "--split-seed", "2"]) == 0
    text = capsys.readouterr().out
    assert "nominal: frames fitted" in text and "graph: converged" in text and "report:" in text
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["learning_curve"] is None and "seed 2" in summary["info"]["split"]
    assert main(["compare", str(small), "--out", str(out), "--no-learning-curve"]) == 1     # exists, no --force
    # a saved tracker result renders again (its residuals are position / orientation errors, not pixels)
    assert main(["report", str(out / "results" / "graph"), "--out", str(tmp_path / "again")]) == 0
    assert "CALIBRATED" in (tmp_path / "again" / "report.md").read_text(encoding="utf-8")


def test_cli_compare_interrupted_leaves_nothing(small, tmp_path, monkeypatch, capsys, quick_figures):
    """Ctrl-C (KeyboardInterrupt) while the report folder is being written: exit 130, no report folder, no
    temp folder. The interrupt is raised right after the figures were written into the temp folder, so the
    test does not race a real signal against the writer (it used to, and lost under load)."""
    import fgcal.report.figures as figures_mod

    real = figures_mod.make_figures
    seen = []

    def figures_then_ctrl_c(comparison, folder, *args, **kwargs):
        real(comparison, folder, *args, **kwargs)
        seen.append(folder)
        assert folder.is_dir() and folder.parent.name.startswith(".interrupted.")
        raise KeyboardInterrupt

    monkeypatch.setattr(figures_mod, "make_figures", figures_then_ctrl_c)
    out = tmp_path / "interrupted"
    assert main(["compare", str(small), "--out", str(out), "--no-learning-curve", "-q"]) == 130
    assert seen, "the report writer never reached its figures"
    assert "interrupted" in capsys.readouterr().err
    assert not out.exists()
    assert list(tmp_path.glob(".interrupted*")) == []


@pytest.mark.skipif(not SERIES_B.is_dir(), reason="shared IPA UR10 data (../shared) not present")
def test_real_series_b_report(tmp_path, quick_figures):
    from fgcal.io.importers.ipa_ur10 import import_ipa_series

    ds = load_dataset(import_ipa_series(SERIES_B, tmp_path / "b"))
    # the joint-harmonic step is tested in test_tracker_harmonics and measured on B in docs/tracker.md: off here
    comp = compare_tracker(ds, learning_curve_sizes=(20,), info={"dataset": str(ds.root)}, cv_harmonics=False)
    out = write_report(comp, tmp_path / "report")
    _check_structure(out, comp)
    assert comp.converged
    nominal = comp.runs["graph"].accuracy["nominal"]
    assert 0.8 < nominal["position_mean_mm"] < 1.3                   # ~1.0 mm uncalibrated (frames fitted)
    for m, run in comp.runs.items():
        a = run.accuracy["tracker"]
        assert a["n"] == 302 and a["position_mean_mm"] < 0.5, m       # staged ~0.42, graph ~0.40 mm
        assert a["orientation_mean_deg"] < nominal["orientation_mean_deg"], m
    assert comp.learning_curve.sizes == [20, 1165]
    assert len(comp.repeatability) == 39
