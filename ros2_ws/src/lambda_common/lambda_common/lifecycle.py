"""Client side of managed nodes: drive a node through its lifecycle services
(lifecycle_msgs ChangeState / GetState, /<node>/change_state and /<node>/get_state)."""
from __future__ import annotations

import time

from lifecycle_msgs.srv import ChangeState, GetState

TRANSITIONS = ('configure', 'activate', 'deactivate', 'cleanup', 'shutdown')


class LifecycleError(RuntimeError):
    """A lifecycle service did not answer, or a transition was refused or failed."""


class LifecycleClient:
    """Lifecycle service clients on ``node`` for managed nodes by name. Another thread spins
    the node (rclpy's service client registers a request's future under its own lock, so no
    lock against the spinning executor is needed, unlike its action client)."""

    def __init__(self, node):
        self.node = node
        self._clients: dict = {}

    def _client(self, kind, name: str):
        key = (kind, name)
        if key not in self._clients:
            service = f"/{name}/{'change_state' if kind is ChangeState else 'get_state'}"
            self._clients[key] = self.node.create_client(kind, service)
        return self._clients[key]

    def _call(self, kind, name: str, request, timeout: float, check=None):
        client = self._client(kind, name)
        end = time.monotonic() + timeout
        while not client.service_is_ready():
            if check is not None:
                check()
            if time.monotonic() > end:
                raise LifecycleError(f'{name}: no lifecycle service within {timeout:.0f} s')
            time.sleep(0.05)
        future = client.call_async(request)
        while not future.done():
            if check is not None:
                check()
            if time.monotonic() > end:
                raise LifecycleError(f'{name}: the lifecycle service did not answer within '
                                     f'{timeout:.0f} s')
            time.sleep(0.01)
        return future.result()

    def state(self, name: str, timeout: float = 10.0) -> str:
        """The node's current state label: 'unconfigured', 'inactive', 'active', 'finalized'."""
        return self._call(GetState, name, GetState.Request(), timeout).current_state.label

    def change(self, name: str, transition: str, timeout: float = 120.0, check=None) -> bool:
        """Request ``transition`` (one of TRANSITIONS, by label: valid from the state it
        names); True if it succeeded, False if the node refused it (not valid in its state) or
        its callback failed. ``check``: called while waiting (e.g. raises if the node's
        process died); LifecycleError after ``timeout`` s (the service included)."""
        if transition not in TRANSITIONS:
            raise ValueError(f"unknown transition '{transition}' (known: "
                             f"{', '.join(TRANSITIONS)})")
        request = ChangeState.Request()
        request.transition.label = transition
        return bool(self._call(ChangeState, name, request, timeout, check).success)

    def destroy(self) -> None:
        for client in self._clients.values():
            self.node.destroy_client(client)
        self._clients.clear()
