"""The default body model (humanoid.urdf and its meshes), shipped as package data."""
