"""The emulator's only use of rclpy internals: taking messages and waiting on one subscription without an executor.

Why: at 1 kHz an executor's ``spin_once`` costs 0.3-0.7 ms in rclpy (its wait set is rebuilt in Python for every
call; measured under load), most of the 1 ms period. The loop instead takes joint_commands from the subscription's
handle every step, and in lockstep/paced blocks on a wait set that holds that subscription alone, built once.
These are the calls rclpy's own executor makes (``Subscription.handle`` is public, the methods on it and
``WaitSet`` live in ``rclpy.impl.implementation_singleton``, which is not). tests/test_hw_sim_loop.py checks every
name used here against the installed rclpy and fails naming what changed.
"""


def take_messages(sub, on_message, limit: int) -> int:
    """Up to ``limit`` pending messages of ``sub``, each as ``on_message(msg, received_timestamp_ns)`` (0 when the
    rmw gives none). Returns how many were taken."""
    n = 0
    with sub.handle:
        while n < limit:
            info = sub.handle.take_message(sub.msg_type, sub.raw)
            if info is None:
                break
            on_message(info[0], info[1].get('received_timestamp') or 0)
            n += 1
    return n


def take_service_requests(srv, limit: int) -> int:
    """Up to ``limit`` pending requests of ``srv``, answered with its callback, as the executor would."""
    n = 0
    while n < limit:
        with srv.handle:
            taken = srv.handle.service_take_request(srv.srv_type.Request)
        request, header = taken if taken is not None else (None, None)
        if header is None:
            break
        srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        n += 1
    return n


class SubscriptionWaiter:
    """Blocks until one subscription has data (an rcl wait set holding only it, built on first use)."""

    def __init__(self, context, sub):
        self._context, self._sub, self._ws = context, sub, None

    def wait(self, timeout_s: float):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        if self._ws is None:
            with self._context.handle:
                self._ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, self._context.handle)
        with self._sub.handle:
            self._ws.clear_entities()
            self._ws.add_subscription(self._sub.handle)
            self._ws.wait(int(timeout_s * 1e9))
