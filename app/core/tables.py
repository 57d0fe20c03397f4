"""Imports every domain's tables so ``Base.metadata`` is complete (for Alembic and tests)."""

from app.assembly import models as assembly_models
from app.auth import models as auth_models
from app.bim import models as bim_models
from app.core.models import Base
from app.inspection import models as inspection_models
from app.jobs import models as jobs_models
from app.robots import models as robots_models
from app.sites import models as sites_models
from app.vision import models as vision_models

__all__ = [
    "Base",
    "assembly_models",
    "auth_models",
    "bim_models",
    "inspection_models",
    "jobs_models",
    "robots_models",
    "sites_models",
    "vision_models",
]
