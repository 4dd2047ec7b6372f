"""Flexible-joint robot plant simulator: models, sensors, trajectories, plant node (seed ch. 2, App. A/B)."""
