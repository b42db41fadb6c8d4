"""Comparison reports: numbers, report folder structure, atomic writes, CLI compare / report, tutorial script."""

from __future__ import annotations

import base64
import csv
import json
import re
import runpy
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import fgcal  # noqa: E402
from fgcal.cli.main import main  # noqa: E402
from fgcal.experiments.compare import compare, learning_curve_sizes, restrict_calibration  # noqa: E402
from fgcal.report import ReportError, write_report  # noqa: E402
from fgcal.report.figures import FIGURES  # noqa: E402
from fgcal.report.tables import report_tables  # noqa: E402
from fgcal.sim.simulate import load_sim_config, simulate  # noqa: E402
from fgcal.solvers.core.inputs import prepare  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SIM = REPO / "configs/sim/paper_ur5_ram.yaml"


def _dataset(folder: Path, **overrides) -> Path:
    simulate(load_sim_config(SIM, {"mode": "corners", **overrides}), folder, force=True)
    return folder


@pytest.fixture(scope="module")
def problem(tmp_path_factory):
    ds = _dataset(tmp_path_factory.mktemp("ds") / "sim", n_calibration=20, n_validation=8, repeats=2)
    return prepare(fgcal.load_dataset(ds))[0]


@pytest.fixture(scope="module")
def report(problem, tmp_path_factory):
    comp = compare(problem, learning_curve_sizes=(6,), seed=0, title="test comparison")
    folder = write_report(comp, tmp_path_factory.mktemp("rep") / "report")
    return comp, folder


def test_learning_curve_sizes_are_capped_and_end_at_the_full_set():
    assert learning_curve_sizes(20) == [6, 10, 12, 15, 17, 20]
    assert learning_curve_sizes(23)[-2:] == [22, 23]
    assert learning_curve_sizes(100)[-2:] == [70, 100]
    assert learning_curve_sizes(20, (6, 12)) == [6, 12, 20]


def test_restrict_calibration_keeps_the_validation_set(problem):
    cal = np.nonzero(problem.is_calibration)[0]
    sub = restrict_calibration(problem, cal[:5])
    assert sub.is_calibration.sum() == 5
    assert (~sub.is_calibration).sum() == (~problem.is_calibration).sum()
    np.testing.assert_array_equal(sub.joints[~sub.is_calibration], problem.joints[~problem.is_calibration])
    np.testing.assert_array_equal(sub.truth["joints"][~sub.is_calibration],
                                  problem.truth["joints"][~problem.is_calibration])


def test_comparison_numbers(report):
    comp, _ = report
    assert comp.methods == ["staged", "graph"] and comp.converged
    for m, run in comp.runs.items():
        # the report's truth errors are the solver's own scoring (same registration)
        mine, theirs = run.accuracy["truth"], run.result.camera_evaluation.vs_truth
        assert mine["position_mean_mm"] == pytest.approx(theirs.position_mean_mm, rel=1e-6), m
        assert mine["orientation_max_deg"] == pytest.approx(theirs.orientation_max_deg, rel=1e-6), m
        assert len(mine["orientation_mean_abs_xyz_deg"]) == 3
        assert "camera" in run.accuracy
        assert len(run.repeatability) == comp.info["n_configurations"]      # 2 frames everywhere
        assert all(r.position_mm > 0 and all(v > 0 for v in r.orientation_abc_deg) for r in run.repeatability)
        assert run.parameters.registered and run.parameters.truth is not None
    # both methods beat the nominal model; the graph has sigmas, the staged pipeline none
    nominal = comp.runs["graph"].accuracy["nominal"]["position_mean_mm"]
    assert all(r.accuracy["truth"]["position_mean_mm"] < nominal for r in comp.runs.values())
    assert np.isfinite(comp.runs["graph"].parameters.sigma).all()
    lc = comp.learning_curve
    assert lc.sizes == [6, 20] and lc.reference == "truth"
    full = [r for r in lc.rows if r["method"] == "graph" and r["n_poses"] == 20][0]
    assert full["position_mean_mm"] == pytest.approx(comp.runs["graph"].accuracy["truth"]["position_mean_mm"],
                                                     rel=1e-6)
    six = {r["method"]: r for r in lc.rows if r["n_poses"] == 6}
    assert six["staged"]["status"].startswith("failed") and "7 poses" in six["staged"]["status"]
    assert np.isfinite(six["graph"]["position_mean_mm"]) and six["graph"]["init"] == "hand-eye"
    assert full["choices"] == "cross-validated" and six["graph"]["choices"] == "replayed"   # the full set's choices


def _cells(html_table: str) -> list[str]:
    return [re.sub(r"<[^>]+>", "", c).strip() for c in re.findall(r"<td[^>]*>(.*?)</td>", html_table, re.S)]


def test_report_folder_structure(report):
    comp, folder = report
    html = (folder / "report.html").read_text(encoding="utf-8")
    md = (folder / "report.md").read_text(encoding="utf-8")
    # every figure: written, embedded in the HTML (same bytes), linked from the Markdown
    for key in FIGURES:
        png = folder / "figures" / f"{key}.png"
        assert png.is_file() and png.stat().st_size > 10_000, key
        m = re.search(rf'data-figure="{key}" src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
        assert m is not None, key
        assert base64.b64decode(m.group(1)) == png.read_bytes()
        assert f"(figures/{key}.png)" in md
    assert "src=\"http" not in html and "<link" not in html and "<script" not in html      # self-contained
    # every table: filled, no NaN, same in Markdown and CSV
    tables = {t.key: t for t in report_tables(comp)}
    assert {"status", "accuracy", "per_axis", "reprojection", "parameters", "identifiability", "timings",
            "learning_curve", "repeatability_staged", "repeatability_graph", "overview"} <= set(tables)
    html_tables = dict(re.findall(r'<table data-table="([^"]+)">(.*?)</table>', html, re.S))
    assert set(html_tables) == set(tables)
    for key, body in html_tables.items():
        cells = _cells(body)
        assert cells and all(cells), key
        assert not any(re.search(r"\bnan\b", c, re.I) for c in cells), key
        assert tables[key].title in md
        rows = list(csv.reader((folder / "data" / f"{key}.csv").open(encoding="utf-8")))
        assert rows[0] == tables[key].columns and len(rows) == len(tables[key].rows) + 1
    assert not re.search(r"\bnan\b", md, re.I)
    for name in ("validation_poses", "learning_curve_points", "singular_values", "convergence",
                 "reprojection_histogram", "correlation_graph"):
        assert (folder / "data" / f"{name}.csv").is_file(), name
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    assert summary["methods"] == ["staged", "graph"] and summary["learning_curve"]["sizes"] == [6, 20]
    loaded = fgcal.load_result(folder / "results" / "graph")
    assert loaded.method == "graph" and loaded.converged
    saved_md = (folder / "results" / "graph" / "report.md").read_text(encoding="utf-8")
    assert str(folder / "results" / "graph") in saved_md and ".tmp-" not in saved_md   # commands name the final folder


def test_write_report_refuses_to_overwrite_and_is_atomic(report, tmp_path, monkeypatch):
    comp, _ = report
    out = tmp_path / "r"
    out.mkdir()
    with pytest.raises(ReportError, match="exists"):
        write_report(comp, out)
    import fgcal.report.figures as figures

    def interrupted(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(figures, "make_figures", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_report(comp, tmp_path / "never")
    assert not (tmp_path / "never").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]          # no temp folder left behind


def test_cli_compare_report_force_and_bad_input(tmp_path, capsys, quick_figures):
    ds = _dataset(tmp_path / "small", n_calibration=10, n_validation=4)
    out = tmp_path / "cmp"
    assert main(["compare", str(ds), "--out", str(out), "--no-learning-curve", "-q"]) == 0
    assert f"report: {out / 'report.html'}" in capsys.readouterr().out
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "repeatability (the paper's Table 2) is not available" in md          # no repeated frames
    assert "Learning curve" not in md
    # exists without --force: bad input, one line, nothing solved
    assert main(["compare", str(ds), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
    # one saved result folder -> its own report
    rep = tmp_path / "rep"
    assert main(["report", str(out / "results" / "graph"), "--out", str(rep)]) == 0
    html = (rep / "report.html").read_text(encoding="utf-8")
    assert "data:image/png;base64," in html and (rep / "summary.json").is_file()
    assert main(["report", str(out / "results" / "graph"), "--out", str(rep)]) == 1
    capsys.readouterr()


@pytest.mark.parametrize("argv", [["compare", "/nonexistent/dataset", "--out", "{tmp}/x"],
                                  ["compare", "{tmp}", "--out", "{tmp}/x", "--sizes", "6,a"],
                                  ["report", "/nonexistent/result", "--out", "{tmp}/y"]])
def test_cli_bad_input_is_one_line_exit_1(argv, tmp_path, capsys):
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fgcal ")


def test_tutorial_script_runs(tmp_path, capsys, quick_figures):
    mod = runpy.run_path(str(REPO / "examples" / "compare.py"))
    folder = mod["main"](tmp_path)
    assert (folder / "report.html").is_file() and (tmp_path / "graph-convergence.png").is_file()
    assert "report:" in capsys.readouterr().out


def test_a_renderer_gets_every_report_part_at_once_longest_first(report, tmp_path):
    """``write_report(render=...)`` (the CLI's workers): the figures and the result folders as one list of tasks,
    ordered by :data:`PART_SECONDS` (longest first); what they return is what the report folder gets."""
    from fgcal.report import PART_SECONDS

    comp, folder = report
    calls = []

    def render(fn, keys, shared, stage="", label=""):   # noqa: ANN001, ANN202 - a Renderer that runs here
        calls.append(list(keys))
        values = [fn(*shared, k) if k in ("figure:reprojection", "results:staged") else None for k in keys]
        return lambda: values

    out = write_report(comp, tmp_path / "rendered", render=render)
    (order,) = calls
    assert sorted(order) == sorted([f"figure:{k}" for k in FIGURES] + [f"results:{m}" for m in comp.runs])
    seconds = [PART_SECONDS.get(p.removeprefix("figure:"), 0.3) for p in order]
    assert seconds == sorted(seconds, reverse=True) and order[0] == "figure:learning_curve_axes"
    assert [p.name for p in (out / "figures").iterdir()] == ["reprojection.png"]      # None: no figure
    assert (out / "figures" / "reprojection.png").read_bytes() == (folder / "figures" / "reprojection.png").read_bytes()
    assert (out / "results" / "staged" / "robot.yaml").read_text() == (folder / "results" / "staged" / "robot.yaml"
                                                                        ).read_text()
