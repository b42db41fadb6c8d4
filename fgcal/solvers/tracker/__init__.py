"""Laser-tracker (measurement) datasets: the tracker graph and staged baseline, their CV defaults."""
