"""Domain input errors, free of any web framework.

Pure modules (geometry, vision, bim, assembly, ...) raise :class:`InputError` when what they were given
cannot be used; the API shell turns it into an RFC 9457 problem (422) and the CLI into a message and a
non-zero exit. ``loc`` says where the input is wrong: a field path such as ``("surface", "knots_u", 3)``
or, for text formats, ``line`` and ``column``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class InputProblem:
    """One thing wrong with an input, and where."""

    msg: str
    loc: tuple[str | int, ...] = ()
    line: int | None = None
    column: int | None = None

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"loc": list(self.loc), "msg": self.msg}
        if self.line is not None:
            out["line"] = self.line
        if self.column is not None:
            out["column"] = self.column
        return out


@dataclass
class InputError(ValueError):
    """Input that cannot be used, with every problem found in it."""

    title: str
    problems: list[InputProblem] = field(default_factory=list)

    def __post_init__(self) -> None:
        super().__init__(self.__str__())

    def __str__(self) -> str:
        parts = []
        for p in self.problems:
            where = ".".join(str(x) for x in p.loc)
            if p.line is not None:
                where = f"line {p.line}, column {p.column}" + (f" ({where})" if where else "")
            parts.append(f"{where}: {p.msg}" if where else p.msg)
        return f"{self.title}: " + "; ".join(parts) if parts else self.title

    @classmethod
    def at(cls, title: str, msg: str, *loc: str | int) -> InputError:
        """One problem at one field path."""
        return cls(title, [InputProblem(msg, tuple(loc))])


class NotFoundError(LookupError):
    """A thing the caller named does not exist (API: 404)."""


class ConflictError(RuntimeError):
    """The request contradicts the current state (API: 409)."""
