"""What every process of insitu holds: settings, the database engine and sessions, the broker, the frame bus."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.ext.asyncio import AsyncEngine, AsyncSession, async_sessionmaker

import app.core.tables  # noqa: F401  (every table mapped before the first session)
from app.core.broker import MemoryBroker, RedisBroker, create_broker
from app.core.database import create_engine, create_sessionmaker
from app.core.settings import Settings
from app.core.transport import FrameBus, FrameBusFactory


@dataclass
class ServiceContext:
    settings: Settings
    engine: AsyncEngine
    sessionmaker: async_sessionmaker[AsyncSession]
    broker: MemoryBroker | RedisBroker
    frame_bus: FrameBus

    @classmethod
    def open(cls, settings: Settings, frame_bus_factory: FrameBusFactory) -> ServiceContext:
        """Connect to what ``settings`` name; ``frame_bus_factory`` (``app.streaming.frame_bus.create_frame_bus``)
        makes the frame bus that goes with the broker."""
        engine = create_engine(settings)
        broker = create_broker(settings.broker_url)
        frame_bus = frame_bus_factory(broker, settings.key_prefix, settings.frame_queue_per_robot)
        return cls(settings, engine, create_sessionmaker(engine), broker, frame_bus)

    async def close(self) -> None:
        await self.frame_bus.close()
        await self.broker.close()
        await self.engine.dispose()
