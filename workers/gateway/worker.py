"""The gateway worker (``insitu worker gateway``): the one process that talks to a KUKA arm.

It listens for the controller's RSI datagrams on ``INSITU_GATEWAY_RSI_HOST``:``INSITU_GATEWAY_RSI_PORT``
(the address the controller's RSI ETHERNET object sends to), drives the arm with
:class:`~workers.gateway.kuka.KukaRsiGateway`, and answers robot ``INSITU_GATEWAY_ROBOT_ID``'s commands,
emergency stop and status over the broker (:class:`~workers.gateway.bus.GatewayService`). It comes up as
the robot's stored emergency-stop latch stands (``app.robots.estop_latch``): stopped if it was. The workspace
and speed limits it enforces are settings too. Without a robot id there is no robot to drive: the
worker says so and ends (so the embedded default, whose achiever hosts its simulated robot's gateway
itself, runs no second one).
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.robots.arm.rsi import CorrectionMode
from app.robots.estop_latch import stored_latch
from workers.gateway.bus import GatewayService
from workers.gateway.control import MotionLimits
from workers.gateway.kuka import GatewayConfig, KukaRsiGateway

log = logging.getLogger(__name__)

DEFAULT_RSI_PORT = 49152


class GatewaySettings(BaseSettings):
    """The gateway worker's settings, from ``INSITU_GATEWAY_*`` environment variables."""

    model_config = SettingsConfigDict(env_prefix="INSITU_GATEWAY_", extra="ignore")

    robot_id: int | None = Field(None, description="The robot (API id) this gateway drives; unset: none.")
    rsi_host: str = Field("127.0.0.1", description="Address the RSI sensor socket listens on.")
    rsi_port: int = Field(DEFAULT_RSI_PORT, description="UDP port the controller sends its RSI datagrams to.")
    cycle_s: float = Field(0.012, description="The controller's RSI cycle, seconds (0.004 or 0.012).")
    move_timeout_s: float = Field(60.0, description="A move not complete by then is stopped, seconds.")
    correction: CorrectionMode = Field(
        CorrectionMode.cartesian,
        description="What the controller's RSI configuration reads: Cartesian RKorr, or axis AK from ASPos.",
    )
    workspace_min_m: tuple[float, float, float] = Field(
        MotionLimits.workspace_min_m, description="Lower corner of the allowed tool box, robot base frame, m."
    )
    workspace_max_m: tuple[float, float, float] = Field(
        MotionLimits.workspace_max_m, description="Upper corner of the allowed tool box, robot base frame, m."
    )
    max_linear_speed_m_s: float = Field(MotionLimits.max_linear_speed_m_s, description="Fastest tool speed, m/s.")

    def gateway_config(self) -> GatewayConfig:
        limits = MotionLimits(
            workspace_min_m=self.workspace_min_m,
            workspace_max_m=self.workspace_max_m,
            max_linear_speed_m_s=self.max_linear_speed_m_s,
        )
        return GatewayConfig(
            cycle_s=self.cycle_s,
            move_timeout_s=self.move_timeout_s,
            correction_mode=self.correction,
            host=self.rsi_host,
            port=self.rsi_port,
            limits=limits,
        )


async def run(ctx: Any) -> None:
    """Drive the configured robot until cancelled (see the module docstring)."""
    settings = GatewaySettings()
    if settings.robot_id is None:
        log.info("gateway worker: INSITU_GATEWAY_ROBOT_ID is not set, so there is no robot to drive")
        return
    gateway = await asyncio.to_thread(lambda: KukaRsiGateway(settings.gateway_config()).start())
    log.info("gateway for robot %s: RSI on %s:%s", settings.robot_id, *gateway.address)
    try:
        latch = stored_latch(ctx.sessionmaker, settings.robot_id)
        service = GatewayService(ctx.broker, ctx.settings.key_prefix, settings.robot_id, gateway, stored_latch=latch)
        await service.serve()
    finally:
        await asyncio.to_thread(gateway.close)
