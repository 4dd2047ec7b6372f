"""A test-side rclpy node in its own context: publish, record what arrives, wait for conditions."""
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray

from flexjoint_sim import interfaces as ifc
from flexjoint_sim.rosutil import qos_stream


class Probe:
    def __init__(self, name="probe"):
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.inbox: dict[str, list] = {}
        self.diag: dict[str, dict] = {}
        self.node.create_subscription(DiagnosticArray, ifc.DIAGNOSTICS, self._on_diag, qos_stream(500))

    def _on_diag(self, msg):
        for st in msg.status:
            d = {kv.key: kv.value for kv in st.values}
            d["_message"] = st.message
            self.diag[st.name] = d

    def listen(self, topic, cls, qos=None):
        self.inbox[topic] = []
        self.node.create_subscription(cls, topic, self.inbox[topic].append, qos or qos_stream())

    def publisher(self, topic, cls, qos=None):
        return self.node.create_publisher(cls, topic, qos or qos_stream())

    def client(self, cls, name):
        return self.node.create_client(cls, name)

    # liveness bound (s): generous, so a loaded machine (make test-stress) is slow, not failed; a
    # hang is still caught. Tests never bound how fast the graph runs.
    LIVENESS_S = 300.0

    def wait(self, pred, timeout=LIVENESS_S, what="condition"):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            self.ex.spin_once(timeout_sec=0.05)
        raise AssertionError(f"timed out waiting for {what}; diagnostics: {self.diag}")

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)

    def call(self, client, req, timeout=LIVENESS_S):
        self.wait(client.service_is_ready, timeout, "service")
        fut = client.call_async(req)
        self.wait(fut.done, timeout, "service response")
        return fut.result()

    def count(self, node, kind):
        return int(self.diag.get(node, {}).get(f"count.{kind}", 0))

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
