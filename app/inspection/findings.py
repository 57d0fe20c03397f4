"""Defects and materials found on site: localised sightings merged across frames and visits.

The paper (V-B.1): "As the BIM model has no construction materials and defects information, their location
can not be compared with BIM data ... the sensorfusion approach is utilized to localize building materials
and wall defects" by eq. 7, and "the current date and time are also recorded to keep track of the
inspection time" (Table I: a cement bag, wires, two cracks, each with a position and a date and time).

A :class:`Sighting` is one localised box (:class:`~app.inspection.localise.LocalisedBox`) with its time;
:func:`merge_findings` folds sightings into findings, one per thing: a sighting joins the nearest finding of
its class within ``radius_m`` of its mean position (the mean moves with every sighting), else it starts a
new one. Pass the findings of earlier visits to carry them on: a crack seen again keeps its first time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from app.inspection.localise import LocalisedBox

MERGE_RADIUS_M = 0.3  # sightings of one class nearer than this are one thing (the paper's errors: <= 9 cm)


@dataclass(frozen=True)
class Sighting:
    """A localised box of a defect or material class at ``time_s`` (seconds since the UNIX epoch)."""

    box: LocalisedBox
    time_s: float


@dataclass(frozen=True)
class Finding:
    """One defect or material: its class, mean position (building frame, metres) and size on the wall, the
    best confidence it was seen with and in which frame, when it was first and last seen, how often."""

    class_name: str
    position_building_m: tuple[float, float, float]
    width_m: float
    height_m: float
    confidence: float
    frame_seq: int | None
    first_seen_s: float
    last_seen_s: float
    sightings: int


def _new(sighting: Sighting) -> Finding:
    box = sighting.box
    return Finding(
        box.class_name,
        tuple(float(v) for v in box.centre_building_m),
        box.width_m,
        box.height_m,
        box.confidence,
        box.frame_seq,
        sighting.time_s,
        sighting.time_s,
        1,
    )


def _joined(finding: Finding, sighting: Sighting) -> Finding:
    """``finding`` with ``sighting`` folded into its running means."""
    n, box = finding.sightings, sighting.box
    mean = (np.asarray(finding.position_building_m) * n + box.centre_building_m) / (n + 1)
    better = box.confidence > finding.confidence
    return replace(
        finding,
        position_building_m=tuple(float(v) for v in mean),
        width_m=(finding.width_m * n + box.width_m) / (n + 1),
        height_m=(finding.height_m * n + box.height_m) / (n + 1),
        confidence=box.confidence if better else finding.confidence,
        frame_seq=box.frame_seq if better else finding.frame_seq,
        first_seen_s=min(finding.first_seen_s, sighting.time_s),
        last_seen_s=max(finding.last_seen_s, sighting.time_s),
        sightings=n + 1,
    )


def merge_findings(
    findings: Sequence[Finding], sightings: Sequence[Sighting], radius_m: float = MERGE_RADIUS_M
) -> list[Finding]:
    """``findings`` (from earlier frames or visits) with ``sightings`` merged in, in time order; new things
    are appended in the order first seen."""
    merged = list(findings)
    for sighting in sorted(sightings, key=lambda s: s.time_s):
        position = sighting.box.centre_building_m
        same = [
            (float(np.linalg.norm(np.asarray(f.position_building_m) - position)), i)
            for i, f in enumerate(merged)
            if f.class_name == sighting.box.class_name
        ]
        distance, nearest = min(same, default=(np.inf, -1))
        if distance <= radius_m:
            merged[nearest] = _joined(merged[nearest], sighting)
        else:
            merged.append(_new(sighting))
    return merged
