"""DesignClient answers a service it cannot reach with its own error, never httpx's."""

from __future__ import annotations

import socket

import httpx
import pytest

from embank.clients.design_client import DesignClient
from embank.clients.errors import DesignClientError, ServiceUnreachableError


@pytest.fixture
def closed_port() -> int:
    """A port of 127.0.0.1 that was free a moment ago and has no listener now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def silent_port():
    """A port that accepts connections (the kernel's backlog) but never answers."""
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(8)
        yield server.getsockname()[1]


def test_a_closed_port_raises_service_unreachable_with_the_connect_error_as_cause(closed_port):
    url = f"http://127.0.0.1:{closed_port}"
    with DesignClient(url, timeout_s=5.0) as client, pytest.raises(ServiceUnreachableError) as err:
        client.sites()
    assert isinstance(err.value, DesignClientError)
    assert isinstance(err.value.__cause__, httpx.ConnectError)
    assert (err.value.method, err.value.url) == ("GET", f"{url}/v1/sites")
    assert str(err.value).startswith(f"GET {url}/v1/sites: no answer from the design service")


def test_a_service_that_never_answers_raises_service_unreachable_after_the_timeout(silent_port):
    url = f"http://127.0.0.1:{silent_port}"
    with DesignClient(url, timeout_s=0.2) as client, pytest.raises(ServiceUnreachableError) as err:
        client.site("s-curve")
    assert isinstance(err.value.__cause__, httpx.ReadTimeout)
    assert err.value.url == f"{url}/v1/sites/s-curve"


def test_the_long_poll_and_the_event_stream_wrap_transport_errors_too(closed_port):
    url = f"http://127.0.0.1:{closed_port}"
    with DesignClient(url, timeout_s=5.0) as client:
        with pytest.raises(ServiceUnreachableError) as poll:
            client.latest_revision("s", 1)
        with pytest.raises(ServiceUnreachableError) as stream:  # after its 3 reconnects
            next(client.events("s", reconnects=3, reconnect_wait_s=0.01))
    assert poll.value.url == f"{url}/v1/sites/s/designs/1/revisions/latest"
    assert stream.value.url == f"{url}/v1/sites/s/events"
    assert isinstance(stream.value.__cause__, httpx.ConnectError)


def test_ready_stays_a_plain_false_on_a_closed_port(closed_port):
    with DesignClient(f"http://127.0.0.1:{closed_port}", timeout_s=5.0) as client:
        assert client.ready() is False
        assert client.readiness() == {}
