"""A client of a managed node's lifecycle services, as ``ros2 lifecycle`` uses them.

``ros2 lifecycle get /gauge`` calls ``/gauge/get_state`` (lifecycle_msgs/srv/GetState);
``ros2 lifecycle set /gauge deactivate`` looks the label up in
``/gauge/get_available_transitions`` and sends that transition to ``/gauge/change_state``
(lifecycle_msgs/srv/ChangeState).  The node spinning the client must be spun elsewhere (a
background executor); every call waits on its future.
"""

from __future__ import annotations

import time

from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rclpy.node import Node


class LifecycleClient:
    """The lifecycle services of the node ``target`` (fully qualified, e.g. ``/gauge``)."""

    def __init__(self, node: Node, target: str, timeout: float = 20.0) -> None:
        self.target = target
        self.timeout = timeout
        self.get = node.create_client(GetState, f'{target}/get_state')
        self.change = node.create_client(ChangeState, f'{target}/change_state')
        self.avail = node.create_client(
            GetAvailableTransitions, f'{target}/get_available_transitions'
        )

    def wait(self) -> bool:
        """The three services are offered (within ``timeout``)."""
        return all(c.wait_for_service(self.timeout) for c in (self.get, self.change, self.avail))

    def _call(self, client, request, timeout=None):
        fut = client.call_async(request)
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.005)
        if not fut.done():
            client.remove_pending_request(fut)
            return None
        return fut.result()

    def _query(self, client, request):
        """An idempotent call, sent again when its response is lost (DDS drops a service
        response sent before the client's response reader has matched)."""
        for _ in range(4):
            res = self._call(client, request, self.timeout / 4)
            if res is not None:
                return res
        raise AssertionError(f'{client.srv_name}: no response in {self.timeout} s')

    def state(self) -> str:
        """``ros2 lifecycle get``: the current state's label."""
        return self._query(self.get, GetState.Request()).current_state.label

    def transitions(self) -> list[str]:
        """``ros2 lifecycle list``: the labels of the transitions available now."""
        res = self._query(self.avail, GetAvailableTransitions.Request())
        return [t.transition.label for t in res.available_transitions]

    def set(self, label: str) -> bool:
        """``ros2 lifecycle set TARGET LABEL``: the transition's success."""
        res = self._query(self.avail, GetAvailableTransitions.Request())
        found = {t.transition.label: t for t in res.available_transitions}
        assert label in found, f'{self.target}: {label!r} not available (have {sorted(found)})'
        req = ChangeState.Request()
        req.transition.id = found[label].transition.id
        req.transition.label = label
        done = self._call(self.change, req)
        if done is None:  # the response was lost: the state says whether it happened
            return self.state() == found[label].goal_state.label
        return bool(done.success)
