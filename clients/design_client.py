"""The designer's client: a small typed Python API over the design service's REST routes.

Routes and roles are in docs/service.md; answers are the wire models of ``schemas.service``
and maps come back as ``ElevationMap``. Errors (tree in ``clients/errors.py``)::

    DesignClientError
    +-- ApiError                  the service answered 4xx/5xx (status, title, detail of RFC 9457)
    +-- ServiceUnreachableError   no answer: refused, dropped, DNS, timeout (httpx's as cause)
    +-- SurveyFileError           a survey file whose format cannot be told from its name
    +-- MissingExtraError         a GeoTIFF map without rasterio: names the extra to install

Example::

    with DesignClient("http://127.0.0.1:8000", token) as client:
        client.create_site("s-curve", frame)
        client.upload_survey("s-curve", "drone.laz", source="drone")
        design = client.create_design("s-curve", "examples/s-curve.json")
        revision = client.latest_revision("s-curve", design.id, wait=30)
        desired = client.desired_map("s-curve", design.id)
"""

from __future__ import annotations

import io
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, Literal, overload

import httpx
import numpy as np

from embank.clients.errors import (
    ApiError,
    MissingExtraError,
    ServiceUnreachableError,
    SurveyFileError,
)
from embank.clients.errors import DesignClientError as DesignClientError
from embank.schemas.machines import MachinePublic, PosePublic
from embank.schemas.maps import FramePayload, MapPayload
from embank.schemas.service import (
    DesignPublic,
    PreviewPublic,
    ProgressPublic,
    RevisionPublic,
    SitePublic,
    SurveyPublic,
)
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

MapFormat = Literal["json", "tif", "npy"]
FileFormat = Literal["landxml", "obj", "stl", "glb", "ply", "3dm", "compas", "png"]
PictureKind = Literal["cutfill", "error", "section"]
SURVEY_SUFFIXES = {
    ".json": "application/json",
    ".tif": "image/tiff",
    ".tiff": "image/tiff",
    ".npy": "application/x-npy",
    ".las": "application/vnd.las",
    ".laz": "application/vnd.laszip",
    ".ply": "application/x-ply",
}


PAGE_SIZE = 100  # items per page of a listing (the routes' default limit)
ENDING_EVENTS = ("unauthorized", "forbidden")  # a stream's last event when access ends


@dataclass(frozen=True)
class Event:
    """One Server-Sent Event of a site: id, kind (``revision``, ``progress``, ...) and its data."""

    id: int | None
    kind: str
    data: dict[str, Any]


def preview_map(preview: PreviewPublic) -> ElevationMap:
    """The desired map of a preview asked for with_map=True."""
    if preview.desired is None:
        raise DesignClientError("the preview holds no map: ask for it with with_map=True")
    return MapPayload.model_validate(preview.desired).to_domain()


class DesignClient:
    """A client of one design service; ``token`` is an ``emb_...`` secret (None on --insecure-dev)."""

    def __init__(
        self,
        url: str,
        token: str | None = None,
        *,
        timeout_s: float = 60.0,
        transport: httpx.BaseTransport | None = None,
    ):
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(
            base_url=url.rstrip("/"), headers=headers, timeout=timeout_s, transport=transport
        )

    def __enter__(self) -> DesignClient:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    # --- plumbing -----------------------------------------------------------------------
    @contextmanager
    def _answered(self, method: str, path: str) -> Iterator[None]:
        """Raise httpx's transport errors (refused, dropped, timed out) as ServiceUnreachableError."""
        try:
            yield
        except httpx.TransportError as exc:
            url = str(self._http.base_url).rstrip("/") + path
            reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            raise ServiceUnreachableError(method, url, reason) from exc

    def _request(self, method: str, path: str, **kwargs) -> httpx.Response:
        with self._answered(method, path):
            response = self._http.request(method, path, **kwargs)
        if response.status_code >= 400:
            raise _api_error(response)
        return response

    def _json(self, method: str, path: str, **kwargs) -> Any:
        return self._request(method, path, **kwargs).json()

    # --- service ------------------------------------------------------------------------
    def ready(self) -> bool:
        """True when /readyz answers 200."""
        try:
            return self._http.get("/readyz").status_code == 200
        except httpx.TransportError:
            return False

    def readiness(self) -> dict[str, Any]:
        """The /readyz document (its checks: database, jobs, events, ROS link); {} when unreachable."""
        try:
            body = self._http.get("/readyz").json()
        except (httpx.TransportError, ValueError):
            return {}
        return body if isinstance(body, dict) else {}

    def create_token(self, role: str, sites: list[str], *, label: str = "") -> str:
        """A new token's secret (admin only); the service shows it once."""
        body = {"role": role, "sites": sites, "label": label}
        return self._json("POST", "/v1/tokens", json=body)["token"]

    # --- sites and surveys --------------------------------------------------------------
    def create_site(
        self,
        name: str,
        frame: MapFrame,
        *,
        description: str = "",
        local_origin_m: tuple[float, float, float] | None = None,
    ) -> SitePublic:
        """Create a site on a frame: every survey of the site is put on this grid.

        local_origin_m (x, y, z in the frame's CRS metres) is where the machines' local frame
        and the local mesh files start; None keeps the service's default, the grid's lower-left
        corner rounded to whole metres (docs/service.md).
        """
        body: dict[str, Any] = {
            "name": name,
            "frame": FramePayload.from_domain(frame).model_dump(),
            "description": description,
        }
        if local_origin_m is not None:
            x_m, y_m, z_m = local_origin_m
            body["local_origin"] = {"x_m": x_m, "y_m": y_m, "z_m": z_m}
        return SitePublic.model_validate(self._json("POST", "/v1/sites", json=body))

    def sites(self) -> list[SitePublic]:
        return [SitePublic.model_validate(s) for s in self._json("GET", "/v1/sites")]

    def site(self, name: str) -> SitePublic:
        return SitePublic.model_validate(self._json("GET", f"/v1/sites/{name}"))

    def upload_survey(
        self,
        site: str,
        survey: str | Path | ElevationMap | np.ndarray,
        *,
        source: Literal["drone", "excavator", "manual"] = "manual",
        taken_at: datetime | None = None,
        idempotency_key: str | None = None,
    ) -> SurveyPublic:
        """Upload a survey: a file (map or point cloud, format by suffix), a map, or heights.

        A NumPy array holds heights z[row, col] on the site frame (row 0 south, NaN unknown).
        """
        body, media = _survey_body(survey)
        params: dict[str, str] = {"source": source}
        if taken_at is not None:
            params["taken_at"] = taken_at.isoformat()
        headers = {"Content-Type": media}
        if idempotency_key is not None:
            headers["Idempotency-Key"] = idempotency_key
        path = f"/v1/sites/{site}/surveys"
        return SurveyPublic.model_validate(
            self._json("POST", path, content=body, params=params, headers=headers)
        )

    def surveys(self, site: str) -> list[SurveyPublic]:
        """Every survey of the site, oldest first (read page by page)."""
        pages = self._pages(f"/v1/sites/{site}/surveys", key="id")
        return [SurveyPublic.model_validate(s) for s in pages]

    def survey_map(self, site: str, survey_id: int) -> ElevationMap:
        response = self._request(
            "GET", f"/v1/sites/{site}/surveys/{survey_id}/map", params={"format": "json"}
        )
        return MapPayload.model_validate_json(response.content).to_domain()

    # --- machines -----------------------------------------------------------------------
    def create_machine(
        self, site: str, name: str, *, design_id: int, ros_namespace: str, ros_version: int = 1
    ) -> MachinePublic:
        """Name a machine that builds design_id over ROS on its namespace's topics."""
        body = {
            "name": name,
            "ros_namespace": ros_namespace,
            "ros_version": ros_version,
            "design_id": design_id,
        }
        return MachinePublic.model_validate(
            self._json("POST", f"/v1/sites/{site}/machines", json=body)
        )

    def poses(self, site: str, machine: str, *, after: int = 0) -> list[PosePublic]:
        """Where the machine has been (its newest poses after id ``after``), oldest first."""
        path = f"/v1/sites/{site}/machines/{machine}/poses"
        return [
            PosePublic.model_validate(p) for p in self._json("GET", path, params={"after": after})
        ]

    # --- designs and revisions ----------------------------------------------------------
    def create_design(
        self, site: str, spec: dict[str, Any] | str | Path, *, name: str | None = None
    ) -> DesignPublic:
        """Create a design from a spec document or a JSON file of one (examples/s-curve.json)."""
        if isinstance(spec, str | Path):
            path = Path(spec)
            spec = json.loads(path.read_text())
            name = name or path.stem
        body = {"name": name or "design", "spec": spec}
        return DesignPublic.model_validate(
            self._json("POST", f"/v1/sites/{site}/designs", json=body)
        )

    def preview(
        self,
        site: str,
        design_id: int,
        overrides: dict[str, Any] | None = None,
        *,
        spec: dict[str, Any] | None = None,
        with_map: bool = False,
    ) -> PreviewPublic:
        """The design with overrides ({"crest.width_m": 0.8}) or another spec on the site's
        latest survey: volumes and the balanced free value; with_map adds the desired map
        (``.desired``, map JSON; ``preview_map`` makes an ElevationMap of it). Stores nothing."""
        body: dict[str, Any] = {"overrides": overrides or {}}
        if spec is not None:
            body["spec"] = spec
        path = f"/v1/sites/{site}/designs/{design_id}/preview"
        params = {"format": "json" if with_map else "summary"}
        return PreviewPublic.model_validate(self._json("POST", path, json=body, params=params))

    def designs(self, site: str) -> list[DesignPublic]:
        return [
            DesignPublic.model_validate(d) for d in self._json("GET", f"/v1/sites/{site}/designs")
        ]

    def design(self, site: str, design_id: int) -> DesignPublic:
        return DesignPublic.model_validate(
            self._json("GET", f"/v1/sites/{site}/designs/{design_id}")
        )

    def revisions(self, site: str, design_id: int) -> list[RevisionPublic]:
        """Every revision of the design, oldest first (read page by page)."""
        pages = self._pages(f"/v1/sites/{site}/designs/{design_id}/revisions", key="number")
        return [RevisionPublic.model_validate(r) for r in pages]

    def _pages(self, path: str, *, key: str) -> list[dict[str, Any]]:
        """Every item of a listing that pages with ``after`` (the last item's ``key``) and
        ``limit``: pages are asked for until one comes back short."""
        items: list[dict[str, Any]] = []
        after = 0
        while True:
            page = self._json("GET", path, params={"after": after, "limit": PAGE_SIZE})
            items.extend(page)
            if len(page) < PAGE_SIZE:
                return items
            after = page[-1][key]

    def latest_revision(
        self, site: str, design_id: int, *, wait: float = 0.0, after: int = 0
    ) -> RevisionPublic | None:
        """The newest revision numbered above ``after``; long-polls up to ``wait`` seconds for one.

        None when there is no such revision (after the wait).
        """
        if wait < 0:
            raise ValueError(f"wait must be >= 0 seconds, got {wait!r}")
        base = f"/v1/sites/{site}/designs/{design_id}/revisions"
        deadline = time.monotonic() + wait
        while True:
            with self._answered("GET", f"{base}/latest"):
                response = self._http.get(f"{base}/latest")
            if response.status_code == 200:
                latest = RevisionPublic.model_validate(response.json())
                if latest.number > after:
                    return latest
            elif response.status_code != 404:
                raise _api_error(response)
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            # long-poll: returns as soon as a revision above `after` exists; then ask for the
            # latest again (the list is paged, its last entry need not be the newest)
            params = {"after": after, "timeout": max(1, min(int(left), 30)), "limit": 1}
            self._json("GET", base, params=params, timeout=params["timeout"] + 30)

    @overload
    def desired_map(
        self, site: str, design_id: int, revision: int | None = None, *, format: MapFormat = "json"
    ) -> ElevationMap: ...

    @overload
    def desired_map(
        self, site: str, design_id: int, revision: int | None = None, *, format: FileFormat
    ) -> bytes: ...

    def desired_map(self, site, design_id, revision=None, *, format="json"):
        """The desired surface of a revision (default: the latest).

        json, tif and npy come back as an ElevationMap on the site frame; landxml, obj, stl,
        glb and png as the file's bytes.
        """
        number = revision if revision is not None else self._latest_number(site, design_id)
        path = f"/v1/sites/{site}/designs/{design_id}/revisions/{number}/desired"
        data = self._request("GET", path, params={"format": format}).content
        return self._decode_map(site, data, format)

    def parts(self, site: str, design_id: int, revision: int | None = None) -> np.ndarray:
        """The part layer of a revision (default: the latest): uint8 labels z[row, col] of
        design/parts.py (0 outside, 1 swale, 2 front face, 3 crest, 4 back face)."""
        number = revision if revision is not None else self._latest_number(site, design_id)
        path = f"/v1/sites/{site}/designs/{design_id}/revisions/{number}/parts"
        return parts_from_npy(self._request("GET", path, params={"format": "npy"}).content)

    def design_line(self, site: str, design_id: int, revision: int | None = None) -> np.ndarray:
        """The design line of a revision (default: the latest): N x 2 [x, y] in site metres."""
        number = revision if revision is not None else self._latest_number(site, design_id)
        path = f"/v1/sites/{site}/designs/{design_id}/revisions/{number}/line"
        return line_from_json(self._json("GET", path))

    def picture(
        self, site: str, design_id: int, kind: PictureKind, revision: int | None = None
    ) -> bytes:
        """A PNG picture of a revision: cut/fill, error map or section."""
        number = revision if revision is not None else self._latest_number(site, design_id)
        return self._request(
            "GET", f"/v1/sites/{site}/designs/{design_id}/revisions/{number}/pictures/{kind}"
        ).content

    def progress(self, site: str, design_id: int) -> ProgressPublic:
        """Share of the volume moved and the mean error of the latest survey."""
        return ProgressPublic.model_validate(
            self._json("GET", f"/v1/sites/{site}/designs/{design_id}/progress")
        )

    @overload
    def error_map(
        self, site: str, design_id: int, *, format: Literal["json"] = "json"
    ) -> ElevationMap: ...

    @overload
    def error_map(self, site: str, design_id: int, *, format: Literal["png"]) -> bytes: ...

    def error_map(self, site, design_id, *, format="json"):
        """Latest survey minus desired surface along its normal [m] (NaN unknown), or its PNG."""
        path = f"/v1/sites/{site}/designs/{design_id}/progress/error-map"
        data = self._request("GET", path, params={"format": format}).content
        return self._decode_map(site, data, format)

    def _latest_number(self, site: str, design_id: int) -> int:
        return self._json("GET", f"/v1/sites/{site}/designs/{design_id}/revisions/latest")["number"]

    def _decode_map(self, site: str, data: bytes, fmt: str):
        if fmt == "json":
            return MapPayload.model_validate_json(data).to_domain()
        if fmt == "npy":
            return map_from_npy(data, self.site(site).frame.to_domain())
        if fmt == "tif":
            try:
                import rasterio  # noqa: F401  (the GeoTIFF reader of terrain.io)
            except ModuleNotFoundError:
                raise MissingExtraError("a GeoTIFF map", "tif") from None
            from embank.terrain.io import map_from_bytes

            return map_from_bytes(data, "tif")
        return data

    def desired_file(
        self, site: str, design_id: int, format: MapFormat | FileFormat, revision: int | None = None
    ) -> bytes:
        """The desired surface of a revision (default: the latest) as the bytes of the file the
        service sends in that format (a GeoTIFF needs no rasterio this way)."""
        number = revision if revision is not None else self._latest_number(site, design_id)
        path = f"/v1/sites/{site}/designs/{design_id}/revisions/{number}/desired"
        return self._request("GET", path, params={"format": format}).content

    # --- live events --------------------------------------------------------------------
    def events(
        self,
        site: str,
        *,
        after: int | None = None,
        timeout_s: float | None = None,
        reconnects: int = 5,
        reconnect_wait_s: float = 0.5,
    ) -> Iterator[Event]:
        """The site's Server-Sent Events as they come (from ``after``, else from now on).

        A stream that drops or ends is opened again after the last event received (the
        route's ``after``), waiting reconnect_wait_s, twice that, four times ... (at most 8 s)
        up to ``reconnects`` times in a row; then ServiceUnreachableError. A refusal (401 once the token is revoked, 404) raises
        ApiError. With timeout_s the iteration ends after that many seconds.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        failures = 0
        while True:
            try:
                for event in self._stream_once(site, after, deadline):
                    failures = 0
                    after = event.id if event.id is not None else after
                    yield event
            except ServiceUnreachableError:
                if deadline is not None and time.monotonic() >= deadline:
                    return
                failures += 1
                if failures > reconnects:
                    raise
            else:
                if deadline is not None and time.monotonic() >= deadline:
                    return
                failures += 1  # the stream ended: the server stops, or a proxy cut it
                if failures > reconnects:
                    url = f"{self._http.base_url}/v1/sites/{site}/events"
                    raise ServiceUnreachableError("GET", url, "the event stream kept ending")
            time.sleep(min(reconnect_wait_s * 2 ** (failures - 1), 8.0))

    def _stream_once(self, site: str, after: int | None, deadline: float | None) -> Iterator[Event]:
        """The events of one connection to the stream, until it ends or the deadline."""
        params = {} if after is None else {"after": after}
        left_s = None if deadline is None else deadline - time.monotonic()
        read_timeout = 30.0 if left_s is None else max(0.1, left_s)
        timeout = httpx.Timeout(10.0, read=read_timeout)
        path = f"/v1/sites/{site}/events"
        with (
            self._answered("GET", path),
            self._http.stream("GET", path, params=params, timeout=timeout) as response,
        ):
            if response.status_code >= 400:
                response.read()
                raise _api_error(response)
            try:
                for event in parse_sse(response.iter_lines()):
                    if event.kind in ENDING_EVENTS:  # the token no longer reads the site
                        raise _problem_error(event.data)
                    yield event
                    if deadline is not None and time.monotonic() >= deadline:
                        return
            except httpx.ReadTimeout:
                if deadline is not None and time.monotonic() >= deadline:
                    return
                raise  # quiet past the heartbeats: _answered makes it ServiceUnreachableError


def sse_fields(lines) -> Iterator[tuple[str | None, str, str]]:
    """(id, event type, data) of each event in the lines of a text/event-stream (WHATWG HTML,
    server-sent events), all as text.

    Comment lines (":" first) are skipped; ``data`` lines of one event are joined by newlines;
    an ``id`` holds for the following events until the next one; an event without data lines
    and an unterminated last event are dropped.
    """
    event_id: str | None = None
    kind = "message"
    data: list[str] = []
    for raw in lines:
        line = raw.rstrip("\r")
        if not line:
            if data:
                yield event_id, kind, "\n".join(data)
            kind, data = "message", []
            continue
        if line.startswith(":"):
            continue
        field, _, value = line.partition(":")
        value = value[1:] if value.startswith(" ") else value
        if field == "data":
            data.append(value)
        elif field == "event":
            kind = value
        elif field == "id":
            event_id = value


def parse_sse(lines) -> Iterator[Event]:
    """Events from the lines of a text/event-stream (see ``sse_fields``).

    The id is the last numeric one (ids that are not digits are passed over); the data is
    decoded as JSON (kept as ``{"text": ...}`` when it is not JSON).
    """
    event_id = None
    for raw_id, kind, data in sse_fields(lines):
        if raw_id is not None and raw_id.isdigit():
            event_id = int(raw_id)
        yield Event(event_id, kind, _json_or_text(data))


def _json_or_text(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except ValueError:
        return {"text": text}
    return value if isinstance(value, dict) else {"value": value}


def npy_bytes(z_m: np.ndarray) -> bytes:
    """Heights z[row, col] as the service's npy body: little-endian float32, no pickles."""
    out = io.BytesIO()
    np.save(out, np.asarray(z_m, dtype="<f4"), allow_pickle=False)
    return out.getvalue()


def map_from_npy(data: bytes, frame: MapFrame) -> ElevationMap:
    """An npy body of the service (heights z[row, col]) as a map on frame."""
    return ElevationMap(frame, np.load(io.BytesIO(data), allow_pickle=False))


def parts_from_npy(data: bytes) -> np.ndarray:
    """The service's npy part layer as a 2-D uint8 array of labels."""
    part = np.load(io.BytesIO(data), allow_pickle=False)
    if part.ndim != 2 or part.dtype != np.uint8:
        raise ValueError(f"part layer must be 2-D uint8, got {part.dtype} {part.shape}")
    return part


def line_from_json(doc: dict[str, Any]) -> np.ndarray:
    """``{"design_line_xy": [[x, y], ...]}`` as an N x 2 float64 array."""
    return np.asarray(doc["design_line_xy"], dtype=np.float64).reshape(-1, 2)


def _survey_body(survey) -> tuple[bytes, str]:
    if isinstance(survey, ElevationMap):
        return MapPayload.from_domain(survey).model_dump_json().encode(), "application/json"
    if isinstance(survey, np.ndarray):
        if survey.ndim != 2:
            raise SurveyFileError(
                f"survey array must be 2-D heights z[row, col], got shape {survey.shape}"
            )
        return npy_bytes(survey), "application/x-npy"
    path = Path(survey)
    media = SURVEY_SUFFIXES.get(path.suffix.lower())
    if media is None:
        raise SurveyFileError(
            f"survey file {path.name!r}: suffix must be one of {', '.join(SURVEY_SUFFIXES)}"
        )
    return path.read_bytes(), media


def _api_error(response: httpx.Response) -> ApiError:
    try:
        problem = response.json()
    except ValueError:
        problem = None
    if not isinstance(problem, dict):
        return ApiError(response.status_code, response.reason_phrase, response.text[:500])
    title = str(problem.get("title", response.reason_phrase))
    detail = str(problem.get("detail", response.text[:500]))
    return ApiError(response.status_code, title, detail, problem)


def _problem_error(problem: dict[str, Any]) -> ApiError:
    """The ApiError of a problem carried as an event's data (a stream's last event)."""
    status = problem.get("status")
    return ApiError(
        status if isinstance(status, int) else 401,
        str(problem.get("title", "")),
        str(problem.get("detail", "")),
        problem,
    )
