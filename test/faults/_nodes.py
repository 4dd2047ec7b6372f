"""In-process nodes for the fault tests: one rclpy context each, on the session's domain."""
from contextlib import contextmanager


@contextmanager
def in_process(factory, args=(), **params):
    """A node built in this process in its own rclpy context: `args` are command-line
    `--ros-args` words, `params` parameter overrides. Yields the node (or raises what its
    constructor raised)."""
    import rclpy
    from rclpy.parameter import Parameter
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, args=["node", "--ros-args", *args] if args else None)
    node = None
    try:
        node = factory(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        yield node
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
