"""Visualisation: meshcat viewer, image overlays, plots (optional extra ``viz``)."""
