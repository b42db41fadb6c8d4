"""Typed records the layers above pass to each other: the prepared problem (:mod:`.problem`), the calibration
result and its file format (:mod:`.result`), identifiability (:mod:`.identifiability`), the verdict
(:mod:`.verdict`), a result's report tables (:mod:`.digest`) and the comparisons (:mod:`.comparison`).

Below sim and solvers, so that simulation, planning and reports use them without the solvers (docs/architecture.md).
"""
