"""The building-plan text format of the first paper (section 3.3.2): one instruction a line.

::

    Gripper 0|1                 open (0) or close (1) the gripper
    Goto FRAME x y z a b c      move the tcp to pose (x, y, z, a, b, c) in frame FRAME
    Shift x y z a b c           move the tcp by (x, y, z, a, b, c), axes of the last Goto's frame

Millimetres and degrees; ``a, b, c`` are Euler angles Z-Y'-X'' (KUKA A, B, C). Keywords are written as the
paper writes them (``Gripper``, ``Goto``, ``Shift``: case matters). ``#`` starts a comment, to the end of
the line; blank lines are allowed. :func:`parse` reports every error with its line and column (1-based)
in one :class:`InputError`; :func:`emit` writes the canonical form (single spaces, two decimals), so
``emit(parse(text)) == text`` for every plan the project writes. See ``docs/plan-format.md``.
:func:`line_pose` and :func:`shifted_pose` are what a line means as a pose (metres), for everyone who moves
the tcp by a plan: the achiever and the plan check.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from app.core.problems import InputError, InputProblem
from app.geometry.transforms import T_from_xyzabc

TITLE = "Invalid plan"
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?\Z")
_FRAME = re.compile(r"[A-Za-z_][A-Za-z0-9_:\-]*\Z")
_TOKEN = re.compile(r"\S+")
KEYWORDS = ("Gripper", "Goto", "Shift")


@dataclass(frozen=True)
class Gripper:
    closed: bool
    line: int = 0
    comment: str | None = None


@dataclass(frozen=True)
class Goto:
    frame: str
    xyz_mm: tuple[float, float, float]
    abc_deg: tuple[float, float, float]
    line: int = 0
    comment: str | None = None


@dataclass(frozen=True)
class Shift:
    xyz_mm: tuple[float, float, float]
    abc_deg: tuple[float, float, float]
    line: int = 0
    comment: str | None = None


@dataclass(frozen=True)
class Comment:
    text: str
    line: int = 0


@dataclass(frozen=True)
class Blank:
    line: int = 0


Instruction = Gripper | Goto | Shift
Entry = Instruction | Comment | Blank


@dataclass(frozen=True)
class Plan:
    """Every line of a plan in order; :attr:`steps` are its instructions (what a robot executes)."""

    entries: tuple[Entry, ...]

    @property
    def steps(self) -> list[Instruction]:
        return [e for e in self.entries if isinstance(e, Gripper | Goto | Shift)]


def line_pose(step: Goto | Shift) -> np.ndarray:
    """The pose of a line's ``x y z a b c`` (mm, degrees) in metres: ``Goto`` puts the tcp at
    ``T_ref_frame @ line_pose(step)``."""
    return T_from_xyzabc(np.asarray(step.xyz_mm, dtype=float) / 1000.0, step.abc_deg)


def shifted_pose(R_ref_frame: np.ndarray, T_ref_tcp: np.ndarray, step: Shift) -> np.ndarray:
    """Where ``step`` moves the tcp from ``T_ref_tcp``: by its ``x y z`` along the axes of the last ``Goto``'s
    frame (orientation ``R_ref_frame``, in the same reference frame) and turned by its ``a b c`` about
    those axes, about the tcp point."""
    delta = line_pose(step)
    target = np.array(T_ref_tcp, dtype=float)
    target[:3, 3] += R_ref_frame @ delta[:3, 3]
    target[:3, :3] = R_ref_frame @ delta[:3, :3] @ R_ref_frame.T @ target[:3, :3]
    return target


def _number_text(value: float) -> str:
    return f"{round(value, 2) + 0.0:.2f}"  # + 0.0 turns -0.0 into 0.0


def emit_instruction(step: Instruction) -> str:
    """One instruction in canonical form, without its comment."""
    if isinstance(step, Gripper):
        return f"Gripper {int(step.closed)}"
    values = " ".join(_number_text(v) for v in (*step.xyz_mm, *step.abc_deg))
    return f"Goto {step.frame} {values}" if isinstance(step, Goto) else f"Shift {values}"


def emit(plan: Plan) -> str:
    """The plan's text: one line per entry, each ending in a newline."""
    lines = []
    for entry in plan.entries:
        if isinstance(entry, Blank):
            lines.append("")
        elif isinstance(entry, Comment):
            lines.append(f"# {entry.text}" if entry.text else "#")
        else:
            text = emit_instruction(entry)
            lines.append(f"{text}  # {entry.comment}" if entry.comment else text)
    return "".join(line + "\n" for line in lines)


def _split_comment(raw: str) -> tuple[str, str | None]:
    body, hash_, comment = raw.partition("#")
    return body, (comment.strip() if hash_ else None)


def _numbers(tokens: list[re.Match[str]], line_no: int, problems: list[InputProblem]) -> list[float] | None:
    values, ok = [], True
    for token in tokens:
        text = token.group()
        value = float(text) if _NUMBER.match(text) else math.nan
        if not math.isfinite(value):
            problems.append(InputProblem(f"'{text}' is not a finite number", line=line_no, column=token.start() + 1))
            ok = False
        values.append(value)
    return values if ok else None


def _parse_line(raw: str, line_no: int, problems: list[InputProblem]) -> Entry | None:
    body, comment = _split_comment(raw)
    tokens = list(_TOKEN.finditer(body))
    if not tokens:
        return Comment(comment, line_no) if comment is not None else Blank(line_no)
    keyword, args = tokens[0], tokens[1:]
    word = keyword.group()
    column = keyword.start() + 1
    expected = {"Gripper": 1, "Goto": 7, "Shift": 6}.get(word)
    if expected is None:
        hint = next((k for k in KEYWORDS if k.lower() == word.lower()), None)
        msg = f"unknown instruction '{word}'" + (
            f" (write '{hint}': keywords are case-sensitive)" if hint else " (expected Gripper, Goto or Shift)"
        )
        problems.append(InputProblem(msg, line=line_no, column=column))
        return None
    if len(args) != expected:
        where = args[expected].start() + 1 if len(args) > expected else len(body.rstrip()) + 1
        problems.append(
            InputProblem(f"{word} takes {expected} argument(s), got {len(args)}", line=line_no, column=where)
        )
        return None
    if word == "Gripper":
        if args[0].group() not in ("0", "1"):
            problems.append(
                InputProblem("Gripper takes 0 (open) or 1 (close)", line=line_no, column=args[0].start() + 1)
            )
            return None
        return Gripper(args[0].group() == "1", line_no, comment)
    if word == "Goto":
        frame = args[0].group()
        if not _FRAME.match(frame):
            problems.append(InputProblem(f"'{frame}' is not a frame name", line=line_no, column=args[0].start() + 1))
            return None
        args = args[1:]
    values = _numbers(args, line_no, problems)
    if values is None:
        return None
    xyz, abc = (values[0], values[1], values[2]), (values[3], values[4], values[5])
    return Goto(frame, xyz, abc, line_no, comment) if word == "Goto" else Shift(xyz, abc, line_no, comment)


def parse(text: str) -> Plan:
    """Read a plan; every malformed line is reported (line, column) in one :class:`InputError`, and so is a
    plan without an instruction (a run of it would complete at once with nothing built)."""
    problems: list[InputProblem] = []
    entries = []
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # the newline that ends the last line
    for line_no, raw in enumerate(lines, start=1):
        entry = _parse_line(raw.rstrip("\r"), line_no, problems)
        if entry is not None:
            entries.append(entry)
    plan = Plan(tuple(entries))
    if not problems and not plan.steps:
        problems.append(
            InputProblem("no instruction (Gripper, Goto or Shift): nothing for a robot to do", line=1, column=1)
        )
    if problems:
        raise InputError(TITLE, problems)
    return plan
