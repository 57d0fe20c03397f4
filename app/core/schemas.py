"""Pydantic types shared by every domain's API schemas: finite numbers, rigid 4x4 poses, pages."""

from __future__ import annotations

from typing import Annotated, Any, get_args

import numpy as np
from fastapi import Path
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from app.geometry.transforms import is_rigid

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]

# Row ids fit the id columns of both databases (PostgreSQL INTEGER: signed 32-bit; SQLite's is 64-bit): a
# larger one is a 422, never an overflow in the database driver.
ROW_ID_MAX = 2**31 - 1
RowId = Annotated[int, Path(ge=1, le=ROW_ID_MAX)]


def _check_rigid(rows: list[list[float]]) -> list[list[float]]:
    if len(rows) != 4 or any(len(r) != 4 for r in rows):
        raise ValueError("a pose is a 4x4 matrix")
    if not is_rigid(np.asarray(rows, dtype=float), tol=1e-4):
        raise ValueError("not a rigid transform: the rotation must be orthonormal with det +1, last row 0 0 0 1")
    return rows


Pose4x4 = Annotated[
    list[Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)]],
    Field(min_length=4, max_length=4, description="4x4 homogeneous rigid transform, metres"),
    AfterValidator(_check_rigid),
]


class ApiModel(BaseModel):
    """Base of request bodies: unknown fields are an error, not silently dropped, and a value of the wrong JSON
    type is an error at its field, not coerced (strict: ``false`` is no number, ``0`` no boolean, ``"1"`` no
    integer). A JSON integer is still a valid float, and an integral number (``7.0``) a valid integer. An enum
    field says ``Field(strict=False)``: JSON carries its values, never its instances."""

    model_config = ConfigDict(extra="forbid", strict=True)

    @model_validator(mode="before")
    @classmethod
    def _integral_numbers_are_integers(cls, data: Any) -> Any:
        """JSON has one number type, and JSON Schema's ``integer`` is any number without a fraction (``7.0``
        too): an integer field takes it as the integer it is, as the OpenAPI schema promises."""
        if not isinstance(data, dict):
            return data
        for name, field in cls.model_fields.items():
            value = data.get(name)
            takes_int = field.annotation is int or int in get_args(field.annotation)
            if takes_int and isinstance(value, float) and value.is_integer():
                data = {**data, name: int(value)}
        return data


class OrmModel(BaseModel):
    """Base of responses, read from table rows or built by the views."""

    model_config = ConfigDict(from_attributes=True)


class PageParams(BaseModel):
    limit: int = Field(100, ge=1, le=1000)
    offset: int = Field(0, ge=0)
