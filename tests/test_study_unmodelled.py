"""studies/study_unmodelled.py: a failing solve is a row with its error, the table and JSON are written."""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "studies" / "study_unmodelled.py"


def _tool():
    spec = importlib.util.spec_from_file_location("study_unmodelled", TOOL)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["study_unmodelled"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_study_rows_errors_and_table(tmp_path, capsys):
    tool = _tool()
    assert tool.parse_variant("default") == {}
    assert tool.parse_variant("estimate_noise=False model=poe") == {"estimate_noise": False, "model": "poe"}
    args = argparse.Namespace(setups=["eye-in-hand-charuco"], effects=["print_scale"], seeds=[0], n_cal=8, n_val=3,
                              mode="corners", method="graph", variants=["default", "no_such_option=1"], workers=1,
                              keep=str(tmp_path / "sets"))
    rows = tool.run(args)
    assert [(r["effect"], r["variant"]) for r in rows] == [("exact", "default"), ("exact", "no_such_option=1"),
                                                           ("print_scale", "default"),
                                                           ("print_scale", "no_such_option=1")]
    assert "no_such_option" in rows[1]["error"] and "error" not in rows[0]
    assert rows[0]["dP_mm"] > 0 and rows[0]["status"] and rows[2]["dP_mm"] > rows[0]["dP_mm"]
    assert "[4/4] eye-in-hand-charuco print_scale seed 0" in capsys.readouterr().out
    md = tmp_path / "t.md"
    md.write_text("intro\n<!-- results -->\nold\n<!-- /results -->\nafter\n")
    tool.write_markdown(md, tool.markdown(rows, "header"))
    text = md.read_text()
    assert text.startswith("intro\n<!-- results -->\nheader") and text.endswith("<!-- /results -->\nafter\n")
    assert "| eye-in-hand-charuco | print_scale | default |" in text and "Errors (" in text and "old" not in text
    assert json.loads(tool.dump_json({"machine": "m"}, rows))["rows"] == json.loads(json.dumps(tool._jsonable(rows)))
