"""What every process of insitu holds: settings, the database engine and sessions, the broker."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.ext.asyncio import AsyncEngine, AsyncSession, async_sessionmaker

import app.core.tables  # noqa: F401  (every table mapped before the first session)
from app.core.broker import MemoryBroker, RedisBroker, create_broker
from app.core.database import create_engine, create_sessionmaker
from app.core.settings import Settings


@dataclass
class ServiceContext:
    settings: Settings
    engine: AsyncEngine
    sessionmaker: async_sessionmaker[AsyncSession]
    broker: MemoryBroker | RedisBroker

    @classmethod
    def open(cls, settings: Settings) -> ServiceContext:
        engine = create_engine(settings)
        return cls(settings, engine, create_sessionmaker(engine), create_broker(settings.broker_url))

    async def close(self) -> None:
        await self.broker.close()
        await self.engine.dispose()
