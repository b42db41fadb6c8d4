"""Calibration history and the drift check (camera and tracker): hypotheses, check models, tests."""
