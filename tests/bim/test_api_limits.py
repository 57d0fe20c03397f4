"""The IFC upload's body limit (INSITU_MAX_IFC_BYTES): a larger file is a 413 before anything is stored."""

from __future__ import annotations

import pytest

from app.core.settings import Settings
from tests.bim.test_api import OPEN_HOUSE, upload
from tests.conftest import shared_data

LIMIT_BYTES = 64 * 1024


@pytest.fixture
def settings(settings: Settings) -> Settings:
    return settings.model_copy(update={"max_ifc_bytes": LIMIT_BYTES})


async def test_an_ifc_file_over_the_limit_is_413_and_stores_nothing(client, tokens, settings) -> None:
    model = shared_data(OPEN_HOUSE, "the IfcOpenHouse model")
    assert model.stat().st_size > LIMIT_BYTES
    response = await upload(client, tokens, model)
    assert response.status_code == 413 and response.headers["content-type"] == "application/problem+json"
    assert str(LIMIT_BYTES) in response.json()["detail"]
    assert not (settings.data_dir / "bim").exists()
    small = await client.post(
        f"/api/v1/sites/{tokens.site_id}/bim",
        files={"file": ("small.ifc", b"ISO-10303-21;\nHEADER;\nENDSEC;\n", "application/octet-stream")},
        headers=tokens.header("supervisor"),
    )
    assert small.status_code == 201, small.text
