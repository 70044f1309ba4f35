"""service.http.limits: per-role upload limits, and the decode deadline."""

import time

import pytest

from embank.service.errors import MapRejected, NotReady
from embank.service.http.limits import Deadline, upload_limits
from embank.service.settings import Settings


def test_upload_limits_take_the_role_override_else_the_global_limit():
    settings = Settings(
        max_cells=1000,
        max_points=500,
        max_header_bytes=4096,
        role_max_cells={"excavator": 10},
        role_max_points={"viewer": 5},
    )
    digger = upload_limits(settings, "excavator")
    assert (digger.max_cells, digger.max_points, digger.max_header_bytes) == (10, 500, 4096)
    designer = upload_limits(settings, "designer")
    assert (designer.max_cells, designer.max_points) == (1000, 500)
    assert upload_limits(settings, "viewer").max_points == 5


def test_deadline_names_its_limit_and_stops_for_a_shutdown():
    Deadline(60.0).check("gridding")
    expired = Deadline(1e-6)
    time.sleep(0.001)
    with pytest.raises(MapRejected) as caught:
        expired.check("gridding the las upload")
    assert caught.value.detail == (
        "gridding the las upload took longer than the limit of 1e-06 s (decode_timeout_s)"
    )
    with pytest.raises(NotReady, match="the service is shutting down; gridding was stopped"):
        Deadline(60.0, lambda: True).check("gridding")
