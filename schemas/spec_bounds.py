"""The section parameters of an embankment spec with their bounds, read from the spec's
JSON Schema (schemas/design_spec.schema.json, written from design.spec_fields), so sliders
span what the schema admits. A section parameter is a field that is a number or varies
along the station (oneOf a number, a sine and a table)."""

from __future__ import annotations

from pydantic import BaseModel, Field

from embank.schemas.spec_components import design_spec_schema


class SectionParameter(BaseModel):
    path: str = Field(description="dotted spec path, e.g. swale.depth_m")
    unit: str = Field(description="m or deg, from the name's suffix")
    minimum: float
    maximum: float
    exclusive_minimum: bool = Field(description="the minimum itself is refused")
    exclusive_maximum: bool = Field(description="the maximum itself is refused")
    description: str = ""


def section_parameters(schema: dict | None = None) -> list[SectionParameter]:
    """Every section parameter, in the schema's order (paper Fig. 5), with the bounds of its
    plain-number form (a modulated value's base obeys the same bounds)."""
    doc = design_spec_schema() if schema is None else schema
    parts = doc["oneOf"][0]["properties"]
    out = []
    for part, group in parts.items():
        for name, node in group.get("properties", {}).items():
            forms = node.get("oneOf", [])
            number = next((n for n in forms if n.get("type") == "number"), None)
            if number is None:
                continue
            low_open, high_open = "exclusiveMinimum" in number, "exclusiveMaximum" in number
            out.append(
                SectionParameter(
                    path=f"{part}.{name}",
                    unit="deg" if name.endswith("_deg") else "m",
                    minimum=number["exclusiveMinimum" if low_open else "minimum"],
                    maximum=number["exclusiveMaximum" if high_open else "maximum"],
                    exclusive_minimum=low_open,
                    exclusive_maximum=high_open,
                    description=node.get("description", ""),
                )
            )
    return out
