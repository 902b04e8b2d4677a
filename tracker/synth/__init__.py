"""Synthetic multi-camera takes rendered from the body model."""
