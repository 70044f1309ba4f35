"""Errors of the designer's client: one root, so a caller catches ``DesignClientError`` alone.

Error tree::

    DesignClientError
     +-- ApiError                  the service answered 4xx/5xx (status, title, detail of RFC 9457)
     +-- ServiceUnreachableError   no answer: connection refused or dropped, DNS, a timeout
     |                             (the httpx.TransportError is its ``__cause__``)
     +-- SurveyFileError           a survey file whose format cannot be told from its name
     |                             (also a ValueError)
     +-- MissingExtraError         a reader the light client does not carry (also an
                                   ImportError): its message names the extra to install

Each stays importable from ``embank.clients.design_client``.
"""

from __future__ import annotations

from typing import Any


class DesignClientError(Exception):
    """Any failure of the designer's client."""


class ApiError(DesignClientError):
    """The service refused a request; ``status`` and the problem's ``title`` and ``detail``."""

    def __init__(self, status: int, title: str, detail: str, problem: dict[str, Any] | None = None):
        super().__init__(f"{status} {title}: {detail}")
        self.status = status
        self.title = title
        self.detail = detail
        self.problem = problem or {}


class ServiceUnreachableError(DesignClientError):
    """The request got no answer: ``method`` and ``url`` say which, ``__cause__`` why."""

    def __init__(self, method: str, url: str, reason: str) -> None:
        super().__init__(f"{method} {url}: no answer from the design service ({reason})")
        self.method = method
        self.url = url


class SurveyFileError(DesignClientError, ValueError):
    """A survey file whose format is not known from its suffix."""


class MissingExtraError(DesignClientError, ImportError):
    """What was asked needs a library of an optional extra of ``embank-client``."""

    def __init__(self, what: str, extra: str) -> None:
        super().__init__(
            f"{what} needs the {extra!r} extra: pip install 'embank-client[{extra}]' "
            "(or use desired_file(..., format=...) for the file's bytes)"
        )
        self.extra = extra
