"""The gateway worker's RSI correction mode comes from its environment, as the controller's RSI configuration
chooses: Cartesian RKorr by default, axis AK when asked; anything else is refused at start."""

from __future__ import annotations

import pydantic
import pytest

from app.robots.arm.rsi import CorrectionMode
from workers.gateway.worker import GatewaySettings


def test_the_correction_mode_is_the_rsi_configurations(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("INSITU_GATEWAY_CORRECTION", raising=False)
    assert GatewaySettings().gateway_config().correction_mode == CorrectionMode.cartesian
    monkeypatch.setenv("INSITU_GATEWAY_CORRECTION", "AK")
    assert GatewaySettings().gateway_config().correction_mode == CorrectionMode.joint
    monkeypatch.setenv("INSITU_GATEWAY_CORRECTION", "RKORR-ish")
    with pytest.raises(pydantic.ValidationError, match="correction"):
        GatewaySettings()
