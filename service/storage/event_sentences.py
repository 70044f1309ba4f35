"""Each event of a site's log in words, one line: what the site page shows for a live event.

The words are made once, here, from the payloads of service.storage.event_payloads: the
stream sends each event's line with it (service.watch.feed, ``sentence`` beside the payload's
fields), and the timeline's entries say the same (service.http.timeline_out). A payload
without a field its kind's line needs gets the short form, its plain fields in a row.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

CAUSES = {"survey": "a new survey", "design": "a new design", "spec": "a spec change"}
SHORT_MAX_CHARS = 160


def _rounded(value: float) -> int:
    """A number to the nearest whole, halves up (as JavaScript's Math.round)."""
    return math.floor(value + 0.5)


def percent_words(share: float | None) -> str:
    """A share [0, 1] as whole percent."""
    return "?" if share is None else f"{_rounded(100 * float(share))} %"


def mm_words(value_m: float | None) -> str:
    """A length [m] as whole millimetres."""
    return "?" if value_m is None else f"{_rounded(1000 * float(value_m))} mm"


def _survey(d: Mapping) -> str:
    return f"survey {d['survey_id']} from {d['source']} stored"


def _survey_failed(d: Mapping) -> str:
    line = f"a survey from {d['source']} was refused: {d['error']}"
    if d.get("overlap_share") is not None:
        line += (
            f" (overlap {percent_words(d['overlap_share'])}, "
            f"median |dz| {mm_words(d.get('median_abs_dz_m'))})"
        )
    return line


def _revision(d: Mapping) -> str:
    cause = CAUSES.get(str(d["cause"]), str(d["cause"]))
    balanced = "balanced" if d["balanced"] else "not balanced"
    return (
        f"revision {d['number']} of design {d['design_id']} from survey {d['survey_id']} "
        f"after {cause}, {balanced}"
    )


def _progress(d: Mapping) -> str:
    line = (
        f"progress of design {d['design_id']} revision {d['number']} after survey "
        f"{d['survey_id']}: {percent_words(d['moved_share'])} moved, mean error "
        f"{mm_words(d['mean_error_m'])}"
    )
    if d.get("p95_abs_error_m") is not None:
        line += f", 95 % within {mm_words(d['p95_abs_error_m'])}"
    return line


def _checks(d: Mapping) -> str:
    said = f"failed: {d['error']}" if d["state"] == "failed" else d["state"]
    return f"checks of design {d['design_id']} revision {d['number']} {said}"


def _job_failed(d: Mapping) -> str:
    line = f"a revision job of design {d['design_id']} failed: {d['error']}"
    return line + (f"; the design is {d['design_state']}" if d.get("design_state") else "")


def _spec(d: Mapping) -> str:
    line = f"spec of design {d['design_id']} changed: {', '.join(d['changed']) or 'nothing'}"
    if d["locked_changed"]:
        confirmed = " (confirmed)" if d.get("confirmed") else ""
        line += f"; locked parts changed: {', '.join(d['locked_changed'])}{confirmed}"
    return line


def _pose(d: Mapping) -> str:
    heading_deg = _rounded(float(d["heading_rad"]) * 180 / math.pi)
    return (
        f"{d['machine']} at x {float(d['x_m']):.2f} m, y {float(d['y_m']):.2f} m, "
        f"heading {heading_deg}°"
    )


def _stream_ended(d: Mapping) -> str:
    return f"the stream ended: {d.get('detail') or d.get('title')}"


LINES: dict[str, Callable[[Mapping], str]] = {
    "survey": _survey,
    "survey_failed": _survey_failed,
    "revision": _revision,
    "progress": _progress,
    "checks": _checks,
    "job_failed": _job_failed,
    "spec": _spec,
    "pose": _pose,
    "unauthorized": _stream_ended,
    "forbidden": _stream_ended,
}


def sentence_of(kind: str, payload: Mapping) -> str:
    """The event's line; the short form (its kind, then its plain fields) when a field its
    kind's line needs is missing or of another type, or for a kind without a line."""
    line = LINES.get(kind)
    if line is not None:
        try:
            return line(payload)
        except (KeyError, TypeError, ValueError):
            pass
    plain = ", ".join(
        f"{key} {_js_text(value)}"
        for key, value in payload.items()
        if not isinstance(value, (dict, list))
    )
    return f"{kind.replace('_', ' ')}{': ' + plain if plain else ''}"[:SHORT_MAX_CHARS]


def _js_text(value: object) -> str:
    """A plain JSON value as JavaScript writes it in a template string."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)
