"""Hand-eye-only datasets (robot-reported tool poses): staged + graph solves, the tool-pose prior CV, frame checks."""
