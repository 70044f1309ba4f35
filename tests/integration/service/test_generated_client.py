"""A client generated from schemas/openapi.json by openapi-python-client drives the designer's loop:
create site -> upload survey -> create design -> latest revision -> desired map, all typed."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest
from svc_helpers import start_server

from embank.service.http.openapi import OPENAPI_PATH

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
    latest = importlib.import_module("embank_api.api.revisions.get_latest_revision")
    desired = importlib.import_module("embank_api.api.revisions.get_desired_map")

    server = start_server(
        f"sqlite:///{tmp_path / 'gen.db'}",
        decode_workers=True,
        design_engine="embank.service.pipeline.engine:DesignPackageEngine",
    )
    try:
        client = api.AuthenticatedClient(base_url=server.url, token=server.admin_token, timeout=60)
        frame = models.FramePayload(
            origin_x_m=0.0, origin_y_m=0.0, resolution_m=0.2, rows=150, cols=180
        )
        site = create_site.sync(client=client, body=models.SiteCreate(name="gen", frame=frame))
        assert isinstance(site, models.SitePublic) and site.name == "gen"
        body = models.UploadSurveyFilesBody(file=types.File(payload=SITE_TIF, file_name="site.tif"))
        survey = upload_survey.sync("gen", client=client, body=body)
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
        surface = desired.sync("gen", design.id, 1, client=client)
        assert isinstance(surface, models.MapPayload)
        assert (surface.frame.rows, surface.frame.cols) == (150, 180)
        from embank.schemas.maps import MapPayload

        heights = MapPayload.model_validate(surface.to_dict()).to_domain()
        assert np.isfinite(heights.z_m).all()
    finally:
        server.stop()
