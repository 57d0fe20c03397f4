"""Admin routes that issue, list and revoke API tokens."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from sqlalchemy import select

from app.auth.models import ApiToken
from app.auth.schemas import TokenCreate, TokenCreated, TokenOut
from app.auth.service import Role, create_token
from app.core.auth import ADMIN, forget_token
from app.core.database import SessionDep, get_or_404
from app.core.errors import invalid_field
from app.core.models import utcnow
from app.core.schemas import RowId
from app.robots.models import Robot

router = APIRouter(prefix="/api/v1/tokens", tags=["auth"], dependencies=[Depends(ADMIN)])


@router.post("", status_code=201, response_model=TokenCreated)
async def issue_token(body: TokenCreate, session: SessionDep) -> TokenCreated:
    if body.robot_id is not None and await session.get(Robot, body.robot_id) is None:
        raise invalid_field(f"no robot {body.robot_id}", "body", "robot_id")
    if (body.role is Role.robot) != (body.robot_id is not None):
        raise invalid_field("a robot token needs a robot id, and only a robot token has one", "body", "robot_id")
    secret, row = await create_token(session, body.role, robot_id=body.robot_id, name=body.name)
    await session.commit()
    return TokenCreated(**TokenOut.model_validate(row).model_dump(), token=secret)


@router.get("", response_model=list[TokenOut])
async def list_tokens(session: SessionDep) -> list[ApiToken]:
    return list(await session.scalars(select(ApiToken).order_by(ApiToken.id)))


@router.delete("/{token_id}", status_code=204)
async def revoke_token(token_id: RowId, session: SessionDep) -> None:
    row = await get_or_404(session, ApiToken, token_id, "token")
    row.revoked_at = row.revoked_at or utcnow()
    await session.commit()
    forget_token(token_id)
