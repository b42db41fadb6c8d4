"""Reports a user reads: the verdict first, the next commands, tables instead of key dumps (issue 20 item 7)."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

import fgcal  # noqa: E402
from fgcal.cli.main import main  # noqa: E402
from fgcal.records.digest import next_steps  # noqa: E402
from fgcal.sim.simulate import load_sim_config, simulate  # noqa: E402
from fgcal.solvers.core.inputs import prepare  # noqa: E402
from fgcal.solvers.pipeline import SolveOptions, solve_problem  # noqa: E402

SIM = Path(__file__).resolve().parents[1] / "configs/sim/paper_ur5_ram.yaml"


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    root = tmp_path_factory.mktemp("digest")
    simulate(load_sim_config(SIM, {"mode": "corners", "n_calibration": 12, "n_validation": 5, "repeats": 1}),
             root / "ds", force=True)
    problem = prepare(fgcal.load_dataset(root / "ds"))[0]
    res = solve_problem(problem, "graph", options=SolveOptions(outliers=None))
    res.save(root / "res")
    return res, root


def test_result_report_md_is_tables_with_the_verdict_first(saved):
    res, root = saved
    text = (root / "res" / "report.md").read_text(encoding="utf-8")
    lines = text.splitlines()
    assert lines[2] == f"## Verdict: **{res.get_verdict().status.upper()}**"
    sections = [x for x in lines if x.startswith("## ")]
    assert sections[:3] == [lines[2], "## Next", "## Checks"]
    assert "## Choices" in sections and "## Accuracy" in sections and "## Images" in sections
    # no raw key dump: per-image numbers stay in calibration.yaml, the report names the worst five
    assert "per_image_rms_px." not in text and "- validation_vs_truth" not in text
    assert sum(x.startswith("|") for x in lines) > 20 and len(lines) < 120
    assert "predicted validation tool-position error" in text
    # the checks table lists every check of the verdict; the choices table every cross-validated default
    checks = text.split("## Checks", 1)[1].split("\n## ", 1)[0]
    for c in res.get_verdict().checks:
        assert f"| {c.name.replace('_', ' ')} |" in checks
    choices = text.split("## Choices", 1)[1].split("\n## ", 1)[0]
    for c in res.metrics["choices"]:
        assert f"| {c['what']} | {c['chosen']} |" in choices
    # per-axis columns complete (position and orientation)
    acc = text.split("## Accuracy", 1)[1].split("\n## ", 1)[0]
    row = next(x for x in acc.splitlines() if x.startswith("| calibrated model vs true tool pose"))
    assert "—" not in row


def test_next_steps_name_the_folder_and_the_commands(saved):
    res, root = saved
    assert res.get_verdict().ok
    steps = next_steps(res, str(root / "res"))
    assert steps.usable and not steps.fixes
    assert steps.commands[0].startswith(f"fgcal export {root / 'res'} --format all --out ")
    assert steps.commands[1].startswith(f"fgcal compensate {root / 'res'} --joints ")
    text = (root / "res" / "report.md").read_text(encoding="utf-8")
    assert f"fgcal export {root / 'res'}" in text


def test_fgcal_report_of_a_single_result_has_the_verdict_and_next_commands(saved, capsys, quick_figures):
    res, root = saved
    out = root / "report"
    assert main(["report", str(root / "res"), "--out", str(out), "-q"]) == 0
    md = (out / "report.md").read_text(encoding="utf-8")
    sections = [x for x in md.splitlines() if x.startswith("## ")]
    assert sections[0] == "## Verdict"
    verdict = md.split("## Verdict", 1)[1].split("\n## ", 1)[0]
    assert "| joint graph | CALIBRATED |" in verdict and "### Next" in verdict
    assert f"fgcal export {root / 'res'} --format all" in verdict and "fgcal compensate" in verdict
    assert "**Checks**" in verdict and "**Choices**" in verdict
    per_axis = md.split("**Per-axis validation errors", 1)[1].split("\n\n*", 1)[0]
    rows = [x for x in per_axis.splitlines() if x.startswith("| joint graph")]
    assert rows and all("—" not in x for x in rows)        # orientation columns filled
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.index('data-table="verdict"') < html.index('data-table="status"') and "<h3>Next</h3>" in html
