"""What an inspection concluded about one checklist item: the status vocabulary shared by pipeline and report.

The second paper's pipeline ends in one verdict per BIM item at its goal point: the item is installed (a
stable detection whose localised box overlaps the item's BIM rectangle, IoU over the threshold), not installed
(no consistent detection at a good view), a false detection (a stable box matching no item; kept, listed
apart), needs review (the view was too poor to decide) or unreachable (the robot never got to the goal).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

ItemStatus = Literal["installed", "not_installed", "false_detection", "needs_review", "unreachable"]
ITEM_STATUSES: tuple[ItemStatus, ...] = ("installed", "not_installed", "false_detection", "needs_review", "unreachable")


@dataclass(frozen=True)
class ItemVerdict:
    """One checklist item's (or one unmatched detection's) verdict at its goal point.

    `guid` is the item's IfcGuid, or for a `false_detection` a synthetic key (`"false:<class>:<n>"`).
    `confidence` is the stable box's mean detector confidence (0 when nothing was detected); `coverage` the
    box area over the image area (the paper's measure of how well the view shows the item);
    `position_building_m` the localised box centre in the building frame (eqs. 6-7) and
    `localisation_error_m` its distance to the BIM rectangle's centre, both None without a detection (or when
    the lidar's ray toward it was blocked, so it was confirmed in the image alone);
    `box_px` the stable box `(x1, y1, x2, y2)`; `frame_seq` the frame it was best seen in; `reason` one line
    in words, for the report.
    """

    guid: str
    status: ItemStatus
    confidence: float
    coverage: float
    position_building_m: tuple[float, float, float] | None
    localisation_error_m: float | None
    box_px: tuple[float, float, float, float] | None
    frame_seq: int | None
    reason: str
