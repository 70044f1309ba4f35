"""The connection cap embank serve takes under RLIMIT_NOFILE (service.http.serving.connection_cap):
the cap and the refused connections answered past it fit beside the reserved descriptors."""

from __future__ import annotations

import pytest

from embank.service.http.connections import overflow_of
from embank.service.http.serving import FD_RESERVE, connection_cap


def test_the_cap_is_kept_when_the_descriptors_allow_it():
    assert connection_cap(1000, 20_000) == 1000
    assert connection_cap(1000, None) == 1000


def test_the_cap_is_lowered_to_fit_a_1024_descriptor_limit():
    assert connection_cap(1000, 1024) == 613  # (1024 - 256 - 1) / 1.25


@pytest.mark.parametrize("nofile", [300, 1024, 4096, 65536])
def test_the_cap_and_its_overflow_fit_beside_the_reserve(nofile):
    cap = connection_cap(1_000_000, nofile)
    assert cap + overflow_of(cap) <= nofile - FD_RESERVE
    assert cap >= 1
