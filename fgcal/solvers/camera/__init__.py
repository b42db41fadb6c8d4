"""Joint-reading datasets seen by a camera: the joint graph, the staged pipeline, marker maps, evaluation, camera
and lens model selection."""
