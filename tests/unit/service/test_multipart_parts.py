"""A multipart body's parts counted as it streams in (service.ingest.maps_in.PartCounter):
the same count whatever its chunks, a delimiter cut between two chunks counted once."""

from __future__ import annotations

import pytest

from embank.service.errors import PayloadTooLarge
from embank.service.ingest.maps_in import PartCounter, multipart_file

BOUNDARY = "Xy12"
CONTENT_TYPE = f"multipart/form-data; boundary={BOUNDARY}"


def _body(parts: int) -> bytes:
    field = f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="f"\r\n\r\n--{BOUNDARY[:-1]}\r\n'
    last = f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="file"; filename="m.npy"\r\n\r\n'
    return (field * (parts - 1) + last + f"z\r\n--{BOUNDARY}--\r\n").encode()


def _fed(body: bytes, chunk: int, max_parts: int) -> None:
    counter = PartCounter(CONTENT_TYPE, max_parts)
    for start in range(0, len(body), chunk):
        counter.add(body[start : start + chunk])


@pytest.mark.parametrize("chunk", [1, 2, 5, 7, 8, 9, 64, 10_000])
def test_parts_are_counted_alike_in_any_chunks(chunk):
    body = _body(5)
    _fed(body, chunk, max_parts=5)  # exactly five parts: accepted
    with pytest.raises(PayloadTooLarge, match="more than 4 parts"):
        _fed(body, chunk, max_parts=4)


def test_the_counter_and_the_parser_agree_on_the_limit():
    assert multipart_file(_body(16), CONTENT_TYPE, max_parts=16) == (b"z", "npy")
    with pytest.raises(PayloadTooLarge, match="more than 15 parts"):
        multipart_file(_body(16), CONTENT_TYPE, max_parts=15)
