"""The simulated Scout as a robot on the stream protocol (docs/robot-protocol.md, "A Scout's stream").

:class:`ScoutStream` joins a :class:`~sim.scout.SimulatedScout` and its
:class:`~app.robots.scout.gateway.ScoutGateway` to a :class:`~sim.robot_client.RobotClient`: each control
cycle it obeys the commands the robot has heard (``goal``: navigate there; ``stop``: brake and drop the
goal), runs one gateway cycle and the robot's physics until the next (on the simulation's clock, so at
its pace), sends telemetry (the localised pose, the lidar's frontal range and the goal's status) every
``telemetry_every`` cycles, and, given a simulated site (``sim.bim_world``) and the camera, a JPEG frame
of the PTZ camera rendered by ``render_view`` every ``frame_every`` cycles, its header carrying the pose,
the frontal range and ``T_base_camera``.
"""

from __future__ import annotations

import asyncio
import logging
import math
from typing import Any

import cv2

from app.core.problems import ConflictError
from app.robots.scout.drive import Pose2D
from app.robots.scout.gateway import ScoutGateway
from app.robots.scout.lidar import frontal_range_m
from app.vision.camera import Camera
from sim.bim_world import BimWorld, render_view
from sim.robot_client import RobotClient
from sim.scout import SimulatedScout

log = logging.getLogger(__name__)


class ScoutStream:
    """One simulated Scout speaking the robot protocol through ``client`` (already started)."""

    def __init__(
        self,
        client: RobotClient,
        scout: SimulatedScout,
        gateway: ScoutGateway,
        *,
        camera: Camera | None = None,
        world: BimWorld | None = None,
        telemetry_every: int = 2,
        frame_every: int = 10,
        jpeg_quality: int = 85,
    ) -> None:
        self.client, self.scout, self.gateway = client, scout, gateway
        self.camera, self.world = camera, world
        self.telemetry_every, self.frame_every, self.jpeg_quality = telemetry_every, frame_every, jpeg_quality
        self.goal_id: int | None = None
        self.cycles = 0
        self._heard = 0  # commands of client.record already obeyed

    async def run(self, cycles: int | None = None) -> None:
        """Run ``cycles`` control cycles (None: until cancelled)."""
        period_s = self.gateway.config.control_period_s
        while cycles is None or self.cycles < cycles:
            self._obey()
            await asyncio.to_thread(self._cycle, period_s)
            if self.cycles % self.telemetry_every == 0:
                await self.client.send_telemetry(odometry=self._odometry(), state=self.state())
            if self.world is not None and self.camera is not None and self.cycles % self.frame_every == 0:
                await self.client.send_frame(await asyncio.to_thread(self._frame), self._header())
            self.cycles += 1

    def _cycle(self, period_s: float) -> None:
        self.gateway.tick()
        self.scout.advance(period_s)

    def _obey(self) -> None:
        for command in self.client.record.commands[self._heard :]:
            self._heard += 1
            if command["command"] == "goal":
                goal = command["goal"]
                try:
                    self.goal_id = self.gateway.navigate(Pose2D(goal["x_m"], goal["y_m"], goal["yaw_rad"]))
                except ConflictError as exc:
                    log.warning("goal refused: %s", exc)
            elif command["command"] == "stop":
                self.gateway.stop()
            else:
                log.info("the simulated Scout ignores %r commands", command["command"])

    def _odometry(self) -> dict[str, float]:
        pose = self.gateway.pose
        return {"x_m": pose.x_m, "y_m": pose.y_m, "yaw_rad": pose.yaw_rad}

    def _frontal_range_m(self) -> float | None:
        ranges = self.gateway.ranges
        d = None if ranges is None else frontal_range_m(ranges)
        return d if d is not None and math.isfinite(d) else None

    def state(self) -> dict[str, Any]:
        """What the telemetry's ``state`` says: the frontal range, the goal and its outcome, the e-stop."""
        goal = None if self.goal_id is None else self.gateway.status(self.goal_id)
        return {
            "frontal_range_m": self._frontal_range_m(),
            "goal_id": self.goal_id,
            "goal_status": None if goal is None else str(goal.status),
            "reason": None if goal is None else goal.reason,
            "estopped": self.gateway.estopped,
        }

    def _header(self) -> dict[str, Any]:
        T = self.scout.ptz.T_base_camera(self.scout.pan_rad, self.scout.tilt_rad)
        return {
            "robot_id": self.client.robot_id,
            "odometry": self._odometry(),
            "frontal_range_m": self._frontal_range_m(),
            "T_base_camera": T.tolist(),
        }

    def _frame(self) -> bytes:
        assert self.world is not None and self.camera is not None
        image = render_view(self.world, self.camera, self.scout.T_building_camera(), seed=self.cycles)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        assert ok
        return jpeg.tobytes()
