"""Who a token is (``GET /me``, any role: the dashboard offers controls by it), and the admin routes that
issue, list and revoke API tokens."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends
from sqlalchemy import select

from app.auth.models import ApiToken
from app.auth.schemas import Me, TokenCreate, TokenCreated, TokenOut
from app.auth.service import Principal, Role, create_token
from app.core.auth import ADMIN, forget_token, require
from app.core.database import SessionDep, get_or_404
from app.core.errors import invalid_field
from app.core.models import utcnow
from app.core.schemas import RowId
from app.robots.models import Robot

router = APIRouter(prefix="/api/v1", tags=["auth"])
ANY_ROLE = require(*Role)


@router.get("/me", response_model=Me)
async def who_am_i(principal: Annotated[Principal, Depends(ANY_ROLE)]) -> Me:
    """The calling token's role and, for a robot's token, its robot."""
    return Me(role=principal.role, robot_id=principal.robot_id)


@router.post("/tokens", status_code=201, response_model=TokenCreated, dependencies=[Depends(ADMIN)])
async def issue_token(body: TokenCreate, session: SessionDep) -> TokenCreated:
    if body.robot_id is not None and await session.get(Robot, body.robot_id) is None:
        raise invalid_field(f"no robot {body.robot_id}", "body", "robot_id")
    if (body.role is Role.robot) != (body.robot_id is not None):
        raise invalid_field("a robot token needs a robot id, and only a robot token has one", "body", "robot_id")
    secret, row = await create_token(session, body.role, robot_id=body.robot_id, name=body.name)
    await session.commit()
    return TokenCreated(**TokenOut.model_validate(row).model_dump(), token=secret)


@router.get("/tokens", response_model=list[TokenOut], dependencies=[Depends(ADMIN)])
async def list_tokens(session: SessionDep) -> list[ApiToken]:
    return list(await session.scalars(select(ApiToken).order_by(ApiToken.id)))


@router.delete("/tokens/{token_id}", status_code=204, dependencies=[Depends(ADMIN)])
async def revoke_token(token_id: RowId, session: SessionDep) -> None:
    row = await get_or_404(session, ApiToken, token_id, "token")
    row.revoked_at = row.revoked_at or utcnow()
    await session.commit()
    forget_token(token_id)
