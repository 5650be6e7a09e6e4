"""Prediction: helix (Eq. 5), series (Eq. 6), blend, projection (Eq. 7), cones (Eq. 17),
baselines."""
