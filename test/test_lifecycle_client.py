"""LifecycleClient on a fake clock: a request whose answer never comes is sent again.

Why: rmw_fastrtps drops a service's response when the client's response reader
has not matched the service's writer within 100 ms of the request; beside a
busy process a get_state went unanswered for 30 s that way. The client sends
the request again after RESEND_AFTER_S, then twice as long, ...; a re-sent
transition that the node refuses because the lost one already took it there
counts as done (its state says). No DDS here: fake services, executor, clock.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest
from conftest import import_rclpy

import_rclpy()

from pneumatic_suspension_ros.nodes.lifecycle_client import (  # noqa: E402
    RESEND_AFTER_S,
    LifecycleClient,
    LifecycleError,
)


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class FakeFuture:
    def __init__(self) -> None:
        self.answer: Any = None

    def done(self) -> bool:
        return self.answer is not None

    def result(self) -> Any:
        return self.answer


class FakeService:
    """A service client whose n-th request is answered by `answers[n]` (None: never)."""

    def __init__(self, srv_name: str) -> None:
        self.srv_name = srv_name
        self.answers: list[Any] = []
        self.requests: list[Any] = []
        self.pending: list[FakeFuture] = []
        self.removed: list[FakeFuture] = []

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, request: Any) -> FakeFuture:
        future = FakeFuture()
        n = len(self.requests)
        self.requests.append(request)
        self.pending.append(future)
        if n < len(self.answers):
            future.answer = self.answers[n]
        return future

    def remove_pending_request(self, future: FakeFuture) -> None:
        self.pending.remove(future)
        self.removed.append(future)


class FakeNode:
    def __init__(self) -> None:
        self.services: dict[str, FakeService] = {}

    def create_client(self, _srv_type: Any, name: str) -> FakeService:
        self.services[name.rsplit("/", 1)[-1]] = FakeService(name)
        return self.services[name.rsplit("/", 1)[-1]]


class FakeExecutor:
    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock

    def spin_once(self, timeout_sec: float) -> None:
        self.clock.now += timeout_sec


def state(label: str) -> Any:
    return SimpleNamespace(current_state=SimpleNamespace(label=label))


def reply(success: bool) -> Any:
    return SimpleNamespace(success=success)


@pytest.fixture
def fake() -> tuple[LifecycleClient, FakeNode, FakeClock]:
    clock, node = FakeClock(), FakeNode()
    client = LifecycleClient(node, "plant", FakeExecutor(clock), timeout=10.0, clock=clock)
    return client, node, clock


def test_a_lost_answer_is_asked_for_again_and_the_late_one_is_dropped(fake) -> None:
    client, node, clock = fake
    get = node.services["get_state"]
    get.answers = [None, None, state("inactive")]
    assert client.get_state() == "inactive"
    assert len(get.requests) == 3 and len(get.removed) == 2 and get.pending[-1].done()
    # sent again after 1 s, then after 2 s more
    assert 3 * RESEND_AFTER_S <= clock.now < 3 * RESEND_AFTER_S + 0.1
    assert client.resent == ["get_state", "get_state"]


def test_an_answer_in_time_is_not_asked_for_again(fake) -> None:
    client, node, _ = fake
    node.services["get_state"].answers = [state("active")]
    assert client.get_state() == "active"
    assert len(node.services["get_state"].requests) == 1 and client.resent == []


def test_no_answer_at_all_still_times_out_naming_the_service(fake) -> None:
    client, node, clock = fake
    with pytest.raises(LifecycleError, match=r"^/plant/get_state: no answer within 10 s$"):
        client.get_state()
    assert 10.0 < clock.now < 10.1
    assert len(node.services["get_state"].requests) == 4  # at 0, 1, 3 and 7 s


def test_a_resent_transition_refused_because_the_first_took_it_there_is_done(fake) -> None:
    client, node, _ = fake
    node.services["change_state"].answers = [None, reply(False)]  # the first's answer lost
    node.services["get_state"].answers = [state("inactive"), state("inactive")]
    assert client.change_state("configure")
    assert client.resent == ["change_state configure"]
    assert [r.transition.label for r in node.services["change_state"].requests] == [
        "configure", "configure"]


def test_a_resent_transition_refused_where_the_state_is_not_its_goal_is_refused(fake) -> None:
    client, node, _ = fake
    node.services["change_state"].answers = [None, reply(False)]  # refused twice (a bad value)
    node.services["get_state"].answers = [state("unconfigured")]
    assert not client.change_state("configure")


def test_a_refusal_at_the_first_answer_is_a_refusal_whatever_the_state(fake) -> None:
    client, node, _ = fake
    node.services["change_state"].answers = [reply(False)]
    assert not client.change_state("configure")
    assert node.services["get_state"].requests == []  # not asked: the answer was not lost
