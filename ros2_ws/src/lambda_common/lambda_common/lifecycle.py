"""Client side of managed nodes: drive a node through its lifecycle services
(lifecycle_msgs ChangeState / GetState, /<node>/change_state and /<node>/get_state)."""
from __future__ import annotations

import time

from lifecycle_msgs.srv import ChangeState, GetState

# each transition by label, and the state it leads to when it succeeds
TARGETS = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive',
           'cleanup': 'unconfigured', 'shutdown': 'finalized'}
TRANSITIONS = tuple(TARGETS)
ATTEMPT_S = 2.0         # s before a request without an answer counts as lost


class LifecycleError(RuntimeError):
    """A lifecycle service did not answer in time."""


class LifecycleClient:
    """Lifecycle service clients on ``node`` for managed nodes by name. Another thread spins
    the node (rclpy's service client registers a request's future under its own lock, so no
    lock against the spinning executor is needed, unlike its action client).

    A request can go unanswered: a service counts as ready once some server has a matched
    request reader, before the reply path to this client is matched, and a participant left
    alive without its executor answers nothing. So a request without an answer within
    ATTEMPT_S is sent again, and a transition is confirmed by the state it led to instead of
    being requested twice.
    """

    def __init__(self, node):
        self.node = node
        self._clients: dict = {}

    def _client(self, kind, name: str):
        key = (kind, name)
        if key not in self._clients:
            service = f"/{name}/{'change_state' if kind is ChangeState else 'get_state'}"
            self._clients[key] = self.node.create_client(kind, service)
        return self._clients[key]

    def _call(self, kind, name: str, request, end: float, attempt: float, check=None):
        """The response, or None when none came within ``attempt`` s (LifecycleError at the
        monotonic time ``end``)."""
        client = self._client(kind, name)
        while not client.service_is_ready():
            if check is not None:
                check()
            if time.monotonic() > end:
                raise LifecycleError(f'{name}: no lifecycle service')
            time.sleep(0.05)
        future = client.call_async(request)
        give_up = min(end, time.monotonic() + attempt)
        while not future.done():
            if check is not None:
                check()
            if time.monotonic() > give_up:
                client.remove_pending_request(future)
                if time.monotonic() > end:
                    raise LifecycleError(f'{name}: the lifecycle service did not answer')
                return None
            time.sleep(0.01)
        return future.result()

    def connect(self, name: str, timeout: float = 30.0) -> bool:
        """Create the clients for ``name`` and wait until both services are matched (a new
        client needs discovery first: call it before a transition must happen at once)."""
        clients = [self._client(kind, name) for kind in (ChangeState, GetState)]
        end = time.monotonic() + timeout
        while not all(c.service_is_ready() for c in clients):
            if time.monotonic() > end:
                return False
            time.sleep(0.05)
        return True

    def state(self, name: str, timeout: float = 10.0, check=None) -> str:
        """The node's current state label: 'unconfigured', 'inactive', 'active', 'finalized'."""
        end = time.monotonic() + timeout
        while True:
            response = self._call(GetState, name, GetState.Request(), end, ATTEMPT_S, check)
            if response is not None:
                return response.current_state.label

    def change(self, name: str, transition: str, timeout: float = 120.0, check=None) -> bool:
        """Request ``transition`` (one of TRANSITIONS, by label); True if the node made it,
        False if it refused (not valid in its state) or its callback failed. ``check``:
        called while waiting (e.g. raises if the node's process died); LifecycleError after
        ``timeout`` s (a transition's callback may take long: configure builds the plant)."""
        if transition not in TARGETS:
            raise ValueError(f"unknown transition '{transition}' (known: "
                             f"{', '.join(TRANSITIONS)})")
        end = time.monotonic() + timeout
        before = self.state(name, timeout, check)
        if before == TARGETS[transition]:      # no transition leads from a state to itself
            return False
        request = ChangeState.Request()
        request.transition.label = transition
        while True:
            # the callback runs in the node's executor: the answer may take a while
            response = self._call(ChangeState, name, request, end, max(ATTEMPT_S, 30.0),
                                  check)
            if response is not None:
                return bool(response.success)
            now = self.state(name, end - time.monotonic(), check)
            if now == TARGETS[transition]:
                return True
            if now != before:
                return False

    def destroy(self) -> None:
        for client in self._clients.values():
            self.node.destroy_client(client)
        self._clients.clear()
