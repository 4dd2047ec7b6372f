"""A rosbag2 bag written with `rosbags` alone (no flexjoint code), as another tool would write it."""
import numpy as np

R_A = 0.2
G = 9.81
T0 = 5 * 10**9


def write_foreign_bag(path, d, storage="sqlite3", shuffle=True, with_cmd=True, keep=None, imu_offset_ns=0,
                      joint="joint1", ns="", t0_ns=T0):
    """A rosbag2 folder made with rosbags alone, as `ros2 bag record` would: absolute topic
    names, log time = receive time (jittered, not the stamp order), no flexjoint metadata.
    keep: sample indices to write (default all; every other one = a 500 Hz bag, a random 98 % =
    2 % lost cycles), stamped T0 + k ms; imu_offset_ns: the IMUs stamped that much later;
    ns: a namespace prefix on every topic (a robot recorded under /ns)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    JS, Imu, H, Time = (T["sensor_msgs/msg/JointState"], T["sensor_msgs/msg/Imu"],
                        T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"])
    Q, V = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Vector3"]
    rng = np.random.default_rng(1)
    z9 = np.zeros(9)
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    rows = []
    with Writer(path, version=8 if storage == "sqlite3" else 9, storage_plugin=plugin) as w:
        c = {n: w.add_connection((("/" + ns.strip("/")) if ns else "") + n, t, typestore=ts) for n, t in
             [("/joint_states", "sensor_msgs/msg/JointState"), ("/load/imu_1", "sensor_msgs/msg/Imu"),
              ("/load/imu_2", "sensor_msgs/msg/Imu"), ("/effort_command", "sensor_msgs/msg/JointState"),
              ("/load/joint_states", "sensor_msgs/msg/JointState"), ("/tf", "tf2_msgs/msg/TFMessage")]}
        for k in (range(len(d["theta_m_s"])) if keep is None else [int(i) for i in keep]):
            t = t0_ns + k * 1_000_000
            h = H(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="")
            ti = t + imu_offset_ns
            hi = H(stamp=Time(sec=ti // 10**9, nanosec=ti % 10**9), frame_id="")
            a = d["acc_s"][k]
            msgs = [("/joint_states", JS(header=h, name=[joint], position=np.array([d["theta_m_s"][k] / 80.0]),
                                         velocity=np.array([0.0]), effort=np.array([0.0]))),
                    ("/load/imu_1", Imu(header=hi, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=z9,
                                        angular_velocity=V(x=0.0, y=0.0, z=d["gyro_s"][k]), angular_velocity_covariance=z9,
                                        linear_acceleration=V(x=a * R_A + G, y=0.0, z=0.0), linear_acceleration_covariance=z9)),
                    ("/load/imu_2", Imu(header=hi, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=z9,
                                        angular_velocity=V(x=0.0, y=0.0, z=0.0), angular_velocity_covariance=z9,
                                        linear_acceleration=V(x=a * R_A - G, y=0.0, z=0.0), linear_acceleration_covariance=z9)),
                    ("/load/joint_states", JS(header=h, name=["joint1"], position=np.array([d["theta_l_s"][k]]),
                                              velocity=np.zeros(0), effort=np.zeros(0)))]
            if with_cmd:
                msgs.append(("/effort_command", JS(header=h, name=["joint1"], position=np.zeros(0),
                                                   velocity=np.zeros(0), effort=np.array([d["u"][k]]))))
            for n, m in msgs:
                jitter = int(rng.integers(0, 3_000_000)) if shuffle else 0
                rows.append((t + jitter, n, ts.serialize_cdr(m, m.__msgtype__)))
        rows.sort(key=lambda r: r[0])                      # bag order = "receive" order
        for lt, n, raw in rows:
            w.write(c[n], lt, raw)
    return path
