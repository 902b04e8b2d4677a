"""Readers and writers of the files people already use (TRC, calibration, results)."""
