"""Load-side state estimators (KKF/DKF) and estimator node (seed ch. 3-5)."""
