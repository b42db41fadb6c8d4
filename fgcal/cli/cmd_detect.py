"""``fgcal detect``: detect markers in a dataset's images (parallel, cached) and report speed and accuracy."""

from __future__ import annotations

import argparse

HELP = ("Detect the markers of every image of a dataset (cached in DATASET/.fgcal-cache), print the time per "
        "image and, with --against-truth on simulated data, the corner error against the rendered truth "
        "(RMS per axis [px], centre bias [px], marker scale bias [%%]).")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", help="dataset folder")
    from fgcal.cli.cluster import add_workers_argument
    from fgcal.cli.cmd_solve import add_camera_model_argument

    add_workers_argument(p)
    p.add_argument("--refine", "--corner-refine", dest="refine", default="auto",
                   choices=("auto", "edge", "subpix", "contour", "apriltag", "none"),
                   help="marker corner refinement; auto: the measured default of the target type (docs/vision.md; "
                        "edge: fgcal's unbiased line fit, a marker it cannot fit keeps its subpix corners and is "
                        "counted). Saddle-corner boards and circle grids have their own (docs/targets.md)")
    p.add_argument("--against-truth", action="store_true", help="compare with the true corners (needs truth.yaml)")
    p.add_argument("--no-cache", action="store_true", help="detect again even if cached")
    add_camera_model_argument(p)     # the camera the edge refinement undistorts with
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import fgcal
    from fgcal.cli.progress import progress_for
    from fgcal.errors import DatasetError, InputError
    from fgcal.solvers.core.inputs import camera_stage, detection_stage
    from fgcal.vision.detect import count_reasons, resolve_refine

    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    ds = fgcal.load_dataset(args.dataset)
    refine = resolve_refine(ds.target, args.refine)
    bar = progress_for(args)
    try:
        stage = detection_stage(ds, args.workers, bar.stage("detect"), refine, cache=not args.no_cache,
                                camera=camera_stage(ds, args.camera_model).camera)
        det, stats = stage.detections, stage.stats
    finally:
        bar.close()
    n_markers = sum(len(ids) for ids, _ in det.values())
    ms = stats.get("detection_ms_per_image", float("nan"))
    speed = "taken from the cache" if ms != ms else f"{ms:.1f} ms per image (read + detect, {args.workers} worker(s))"
    what = stats.get("detected_features", "markers")
    centres = ds.detection.get("circle_centres", "conic")
    how = {"saddle corners": "saddle fit of the detection cascade",
           "circle centres": "perspective bias removed" if centres == "conic" else "blob centroids"}.get(
        what, f"refine {refine}")
    print(f"{len(det)} images, {n_markers} {what} ({how}), {speed}, {stats.get('images_skipped_by_detector', 0)} "
          "image(s) without any")
    methods = stats.get("board_detection_methods")
    if methods is not None:
        print("board found by: " + (", ".join(f"{m} {n} image(s)" for m, n in methods.items()) or "no method")
              + f" (cascade {ds.detection.get('method', 'auto')}; docs/targets.md)")
    for reason, n in count_reasons([r for _, r in stage.skipped]).items():
        print(f"  {n:5d} image(s) skipped: {reason}")
    n_fb = stats.get("markers_refine_fallback", 0)
    if n_fb:
        print(f"{n_fb} of {n_markers} markers kept their subpix corners because the {refine} fit failed "
              "(none dropped):")
        for reason, n in stats.get("refine_fallback_reasons", {}).items():
            print(f"  {n:5d} x {reason}")
    if args.against_truth:
        if ds.truth is None or ds.truth.robot is None or ds.truth.joints is None:
            raise DatasetError(f"{ds.root}: --against-truth needs truth.yaml with robot and joints")
        from fgcal.vision.quality import corner_errors_against_truth

        q = corner_errors_against_truth(ds, det)
        unit, whose = ("corners", "board") if what in ("saddle corners", "circle centres") else ("markers", "marker")
        print(f"corner error vs truth: RMS per axis {q['rms_px'][0]:.3f} / {q['rms_px'][1]:.3f} px, centre bias "
              f"{q['centre_bias_px']:.3f} px, {whose} scale bias {q['scale_bias_percent']:+.3f} % "
              f"(median {q['scale_bias_median_percent']:+.3f} %), {q['n_markers']} {unit}")
        for (lo, hi), row in q["by_angle"].items():
            print(f"  view angle {lo:>3.0f}-{hi:<3.0f} deg: {row['n']:5d} {unit}, RMS {row['rms_px']:.3f} px, "
                  f"scale {row['scale_bias_percent']:+.3f} %")
    return 0
