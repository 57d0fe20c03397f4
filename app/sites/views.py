"""Routes for sites and the markers surveyed in their building frame."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from sqlalchemy import select

from app.core.auth import READ, WRITE
from app.core.database import SessionDep, get_or_404
from app.core.errors import Problem
from app.core.schemas import RowId
from app.sites.models import Site, SurveyedMarker
from app.sites.schemas import MarkerCreate, MarkerOut, SiteCreate, SiteOut

router = APIRouter(prefix="/api/v1/sites", tags=["sites"])


@router.post("", status_code=201, response_model=SiteOut, dependencies=[Depends(WRITE)])
async def create_site(body: SiteCreate, session: SessionDep) -> Site:
    if await session.scalar(select(Site.id).where(Site.name == body.name)) is not None:
        raise Problem(409, "Conflict", f"a site named {body.name!r} exists")
    site = Site(name=body.name, description=body.description)
    session.add(site)
    await session.commit()
    return site


@router.get("", response_model=list[SiteOut], dependencies=[Depends(READ)])
async def list_sites(session: SessionDep) -> list[Site]:
    return list(await session.scalars(select(Site).order_by(Site.id)))


@router.get("/{site_id}", response_model=SiteOut, dependencies=[Depends(READ)])
async def read_site(site_id: RowId, session: SessionDep) -> Site:
    return await get_or_404(session, Site, site_id, "site")


@router.post("/{site_id}/markers", status_code=201, response_model=MarkerOut, dependencies=[Depends(WRITE)])
async def create_marker(site_id: RowId, body: MarkerCreate, session: SessionDep) -> SurveyedMarker:
    await get_or_404(session, Site, site_id, "site")
    taken = select(SurveyedMarker.id).where(SurveyedMarker.site_id == site_id, SurveyedMarker.name == body.name)
    if await session.scalar(taken) is not None:
        raise Problem(409, "Conflict", f"site {site_id} has a marker named {body.name!r}")
    marker = SurveyedMarker(site_id=site_id, **body.model_dump())
    session.add(marker)
    await session.commit()
    return marker


@router.get("/{site_id}/markers", response_model=list[MarkerOut], dependencies=[Depends(READ)])
async def list_markers(site_id: RowId, session: SessionDep) -> list[SurveyedMarker]:
    await get_or_404(session, Site, site_id, "site")
    query = select(SurveyedMarker).where(SurveyedMarker.site_id == site_id).order_by(SurveyedMarker.id)
    return list(await session.scalars(query))
