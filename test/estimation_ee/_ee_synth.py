"""Mode K records for the ch. 4 tests (spec 03 §8.1): exact pose trajectories, synthesised sensors."""
import numpy as np

from flexjoint_estimation.ee.kinematic import kinematic_record
from flexjoint_sim import cartesian

TABLE_A2_GYRO = np.array([[1.8434e-4, 4.9530e-6, -2.0275e-6], [4.9530e-6, 5.1036e-4, -1.4175e-6],
                          [-2.0275e-6, -1.4175e-6, 1.2451e-4]])
TABLE_A2_ACCEL = np.array([[7.5071e-3, -1.1562e-3, 4.4898e-4], [-1.1562e-3, 1.5481e-2, -3.0192e-3],
                           [4.4898e-4, -3.0192e-3, 1.3316e-2]])


def short_p2p():
    """S1's move and re-orientation, compressed in time (3.2 s) to keep the tests fast."""
    return cartesian.ch4_p2p(t_go=0.4, t_back=1.8, t_end=3.2)


def vision_record(traj, s, seed=0, Nv=10, D=10, sigma=1.5e-4):
    return kinematic_record(traj, s, {"kind": "vision", "Nv": Nv, "D": D, "sigma": sigma}, seed,
                            imu_cov=(TABLE_A2_GYRO, TABLE_A2_ACCEL))
