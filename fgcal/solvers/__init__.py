"""Solvers, one folder per measurement kind (``camera/``, ``hand_eye/``, ``tracker/``) on what they share
(``core/``: LM, the paper's identification, noise, outliers, CV, bootstrap), the drift check (``drift/``) and the
dispatcher on ``Dataset.kind`` (:mod:`.pipeline`)."""
