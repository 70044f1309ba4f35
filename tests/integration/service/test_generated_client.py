"""A client generated from schemas/openapi.json by openapi-python-client drives the designer's loop:
create site -> raw TIFF survey -> create design -> latest revision -> desired map (map JSON,
GeoTIFF, LandXML, Rhino .3dm) -> preview, typed, the files as bytes."""

from __future__ import annotations

import importlib
import io
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest
from svc_helpers import start_server

from embank.schemas.maps import MapPayload
from embank.service.http.openapi import OPENAPI_PATH
from embank.terrain.io import map_from_bytes

# one pytest-xdist worker runs the module (--dist loadgroup): its module fixtures are made once
pytestmark = pytest.mark.xdist_group("generated_client")
SITE_TIF = files("embank.examples").joinpath("site.tif").read_bytes()
SPEC = json.loads(files("embank.examples").joinpath("s-curve.json").read_text())


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """The package `embank_api` generated into a fresh folder and put on sys.path."""
    out = tmp_path_factory.mktemp("generated")
    tool = Path(sys.executable).parent / "openapi-python-client"
    run = subprocess.run(
        [str(tool), "generate", "--path", str(OPENAPI_PATH), "--meta", "none"]
        + ["--output-path", str(out / "embank_api")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    # every reply is generated: a download the generator cannot read would be left out
    assert "response will be omitted" not in run.stdout + run.stderr, run.stdout
    sys.path.insert(0, str(out))
    yield run.stdout
    sys.path.remove(str(out))
    for name in [m for m in sys.modules if m == "embank_api" or m.startswith("embank_api.")]:
        del sys.modules[name]


def test_the_spec_is_typed_in_the_generated_models(generated):
    models = importlib.import_module("embank_api.models")
    spec = models.EmbankmentSpec.from_dict(SPEC)
    assert isinstance(spec.crest, models.SpecCrest)
    assert isinstance(spec.crest.height_m, models.CrestHeightMModulatedValue)
    assert isinstance(spec.crest.height_m.sine, models.Sine)
    assert spec.crest.height_m.sine.wavelength_m == 20.0
    assert spec.to_dict() == SPEC


def test_the_generated_client_runs_the_designers_loop(generated, tmp_path):
    api = importlib.import_module("embank_api")
    models = importlib.import_module("embank_api.models")
    types = importlib.import_module("embank_api.types")
    create_site = importlib.import_module("embank_api.api.sites.create_site")
    upload_survey = importlib.import_module("embank_api.api.surveys.upload_survey")
    create_design = importlib.import_module("embank_api.api.designs.create_design")
    preview = importlib.import_module("embank_api.api.designs.preview_design")
    latest = importlib.import_module("embank_api.api.revisions.get_latest_revision")
    desired = importlib.import_module("embank_api.api.revisions.get_desired_map")
    desired_file = importlib.import_module("embank_api.api.revisions.get_desired_file")

    server = start_server(
        f"sqlite:///{tmp_path / 'gen.db'}",
        design_engine="embank.service.pipeline.engine:DesignPackageEngine",
    )
    try:
        client = api.AuthenticatedClient(base_url=server.url, token=server.admin_token, timeout=60)
        frame = models.FramePayload(
            origin_x_m=0.0, origin_y_m=0.0, resolution_m=0.2, rows=150, cols=180
        )
        site = create_site.sync(client=client, body=models.SiteCreate(name="gen", frame=frame))
        assert isinstance(site, models.SitePublic) and site.name == "gen"
        raw_tif = types.File(payload=io.BytesIO(SITE_TIF), mime_type="image/tiff")
        survey = upload_survey.sync(
            "gen", client=client, body=raw_tif, format_=models.UploadSurveyFormatType0.TIF
        )
        assert isinstance(survey, models.SurveyPublic), survey
        assert survey.input_format == "tif" and survey.valid_share == 1.0
        design = create_design.sync(
            "gen", client=client, body=models.EmbankmentSpec.from_dict(SPEC)
        )
        assert isinstance(design, models.DesignPublic), design
        assert design.name == "s-curve" and design.latest_revision == 1
        revision = latest.sync("gen", design.id, client=client)
        assert isinstance(revision, models.RevisionPublic)
        assert revision.number == 1 and revision.balanced is True
        volumes = revision.volumes
        assert isinstance(volumes, models.VolumesPublic) and volumes.balanced is True
        assert volumes.fill_m3 == pytest.approx(volumes.swell_factor * volumes.cut_m3, rel=1e-3)
        assert isinstance(volumes.parts["swale"], models.PartVolumesPublic)
        assert isinstance(revision.mean_error_by_part_m, models.ErrorsByPartPublic)

        surface = desired.sync("gen", design.id, 1, client=client)
        assert isinstance(surface, models.MapPayload)
        assert (surface.frame.rows, surface.frame.cols) == (150, 180)
        heights = MapPayload.model_validate(surface.to_dict()).to_domain()
        assert np.isfinite(heights.z_m).all()

        def file_of(fmt: str) -> bytes:
            formats = importlib.import_module("embank_api.models.get_desired_file_format_type_0")
            answer = desired_file.sync(
                "gen", design.id, 1, client=client, format_=formats.GetDesiredFileFormatType0(fmt)
            )
            assert isinstance(answer, types.File), answer
            return answer.payload.read()

        tif = map_from_bytes(file_of("tif"), "tif")
        assert tif.frame == heights.frame and np.array_equal(tif.z_m, heights.z_m)
        landxml = ET.fromstring(file_of("landxml"))
        assert landxml.tag.endswith("LandXML")
        assert _rhino_meshes(file_of("3dm"), tmp_path) == 5  # swale, faces, crest, outside

        previewed = preview.sync(
            "gen",
            design.id,
            client=client,
            body=models.PreviewCreate.from_dict({"overrides": {"crest.width_m": 0.8}}),
        )
        assert isinstance(previewed, models.PreviewPublic)
        assert isinstance(previewed.volumes, models.VolumesPublic)
        assert isinstance(previewed.desired, models.MapPayload)
        assert previewed.desired.frame.rows == 150 and previewed.balanced is True
    finally:
        server.stop()


def _rhino_meshes(data: bytes, tmp_path: Path) -> int:
    import rhino3dm

    path = tmp_path / "desired.3dm"
    path.write_bytes(data)
    model = rhino3dm.File3dm.Read(str(path))
    return sum(isinstance(o.Geometry, rhino3dm.Mesh) for o in model.Objects)
