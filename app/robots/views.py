"""Routes for the robots on a site."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from sqlalchemy import select

from app.auth.service import Role
from app.core.auth import READ, WRITE, require
from app.core.database import SessionDep, get_or_404
from app.core.errors import Problem, invalid_field
from app.core.schemas import RowId
from app.robots.models import Robot
from app.robots.schemas import RobotCreate, RobotOut
from app.sites.models import Site

router = APIRouter(prefix="/api/v1/robots", tags=["robots"])

READ_OWN = require(Role.admin, Role.supervisor, Role.viewer, Role.robot)


@router.post("", status_code=201, response_model=RobotOut, dependencies=[Depends(WRITE)])
async def create_robot(body: RobotCreate, session: SessionDep) -> Robot:
    if await session.get(Site, body.site_id) is None:
        raise invalid_field(f"no site {body.site_id}", "body", "site_id")
    if await session.scalar(select(Robot.id).where(Robot.name == body.name)) is not None:
        raise Problem(409, "Conflict", f"a robot named {body.name!r} exists")
    robot = Robot(**body.model_dump())
    session.add(robot)
    await session.commit()
    return robot


@router.get("", response_model=list[RobotOut], dependencies=[Depends(READ)])
async def list_robots(session: SessionDep) -> list[Robot]:
    return list(await session.scalars(select(Robot).order_by(Robot.id)))


@router.get("/{robot_id}", response_model=RobotOut, dependencies=[Depends(READ_OWN)])
async def read_robot(robot_id: RowId, session: SessionDep) -> Robot:
    return await get_or_404(session, Robot, robot_id, "robot")
