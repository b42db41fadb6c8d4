"""What the counts of a result count (issue 19 item 6): an image the detector skipped is listed once, images
skipped are images (not features), images that only lost features are counted apart."""

from __future__ import annotations

import cv2
import numpy as np

import fgcal
from fgcal.sim.simulate import load_sim_config, simulate
from fgcal.solvers.core.inputs import skip_counts
from fgcal.solvers.hand_eye.hand_eye_only import hand_eye_problem
from tests.conftest import REPO


def test_a_missing_chessboard_is_listed_once_and_counted_as_one_image(tmp_path):
    cfg = load_sim_config(REPO / "configs" / "sim" / "eye_in_hand_chessboard.yaml",
                          {"n_calibration": 5, "n_validation": 2, "samples": "tool_poses"})
    root = simulate(cfg, tmp_path / "ds")
    blank = sorted((root / "images").glob("*.png"))[1]
    cv2.imwrite(str(blank), np.full((720, 1280), 128, np.uint8))
    ds = fgcal.load_dataset(root)
    p, info = hand_eye_problem(ds)
    listed = [why for name, why in p.skipped if name == blank.name]
    assert listed == ["chessboard not found (the whole board must be in view)"]
    assert info["images_skipped_by_detector"] == 1 and info["board_detection_methods"] == {"classic": 6}
    res = fgcal.solve(ds, "staged")
    assert res.metrics["n_images_skipped"] == 1 and res.metrics["n_images_with_features_dropped"] == 0
    assert [s for s in res.skipped if s[0] == blank.name] == [(blank.name, listed[0])]


def test_skip_counts_tell_images_from_features():
    skipped = [("a.png", "chessboard not found"), ("b.png", "2 marker(s) beyond 70° dropped"),
               ("c.png", "marker id(s) [7] are not in the target (ignored)"), ("b.png", "another reason")]
    assert skip_counts(["b.png", "c.png", "d.png"], skipped) == {"n_images_skipped": 1,
                                                                 "n_images_with_features_dropped": 2}
    # with the number of sample images: every image not in the solve, listed or not
    assert skip_counts(["b.png", "c.png"], skipped, n_images=5)["n_images_skipped"] == 3
