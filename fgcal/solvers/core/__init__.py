"""What every kind of solve shares: the LM loop, the staged identification, noise estimation and rounds, robust
outlier stages, cross-validation folds and choices, bootstrap, the verdict's checks, the inputs of image datasets."""
