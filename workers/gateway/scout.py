"""The Scout's gateway, whose drive loop is pure and lives in :mod:`app.robots.scout.gateway` (``sim`` drives
the simulated Scout with it, and ``sim`` does not import workers). These names stay here for the importers
on the worker side until they import it from there."""

from app.robots.scout.gateway import (
    GoalStatus,
    NavigationGoal,
    ScoutGateway,
    ScoutGatewayConfig,
    ScoutRobot,
    drive_limits,
)

__all__ = ["GoalStatus", "NavigationGoal", "ScoutGateway", "ScoutGatewayConfig", "ScoutRobot", "drive_limits"]
