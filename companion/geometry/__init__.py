"""Geometry: rotations, c.g. kinematics (Eqs. 8-11), Frenet frame and intrinsics (Eqs. 1-2)."""
