"""The simulated KUKA site as a robot of the distributed mode: controller, world and base camera, no achiever.

``insitu sim kuka --design DESIGN.json --stream-to URL --robot-id N --robot-token T`` runs it: the
simulated KR C4 (:mod:`sim.kuka`) holds its RSI session with the gateway process (``insitu worker
gateway``) and moves the blocks of the design's site (:func:`sim.scene.site_for_design`: staged where the
plan expects them), and the base camera streams its frames to the API over the robot WebSocket, as a
robot's camera does (:class:`sim.base_camera.StreamedCameraPoses`), stamped with UNIX time: the pose worker's
results reach an achiever in another process (``insitu worker achiever`` with ``INSITU_ACHIEVER_ROBOT_ID``),
which measures pose ages in that clock. RSI is switched on once the robot's gateway answers on the broker.
Nothing here plans or commands: what the arm does comes over RSI.
With ``report`` the site writes where its blocks stand against the design (:func:`sim.assembly.placement_errors`)
to that JSON file, the simulator's truth a test or an operator compares with the run. With ``state`` it keeps
itself (blocks, the one held, arm axes, gripper: :func:`sim.site_state.site_snapshot`, the JSON the embedded
achiever stores with its run) in that file, and a site started again with the same file resumes there, the
blocks it placed where they were, the arm where it stood, as a real site is after its controller restarts.
"""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path
from typing import Any

from app.assembly.design import parse_design
from app.core.broker import create_broker
from app.core.settings import get_settings
from app.geometry.transforms import inv
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from app.robots.gateway_bus import status_topic
from sim.assembly import START_T_BASE_TCP, placement_errors
from sim.base_camera import StreamedCameraPoses, StreamTarget
from sim.kuka import ControllerConfig, SimulatedKukaController
from sim.scene import site_for_design
from sim.site_state import restore_site, site_snapshot
from sim.world import SimClock

GATEWAY_WAIT_S = 120.0


async def _gateway_heard(robot_id: int, timeout_s: float) -> None:
    """Return once robot ``robot_id``'s gateway publishes its status (``TimeoutError`` after ``timeout_s``)."""
    settings = get_settings()
    broker = create_broker(settings.broker_url)
    try:
        async with broker.subscribe(status_topic(settings.key_prefix, robot_id)) as states:
            await asyncio.wait_for(anext(aiter(states)), timeout_s)
    finally:
        await broker.close()


def _write_whole(path: Path, content: Any) -> None:
    """``content`` as JSON into ``path``, replaced whole, so a reader (or a restarted site) never sees half of it."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(content))
    tmp.replace(path)


class KukaSite:
    """The site of ``design_json``: its controller sends RSI to ``rsi_address`` with ``controller_config``
    on a :class:`SimClock` of ``time_scale``; its base camera streams to ``target`` (noise ``seed``). Its
    ``report`` and ``state`` files (None: none) are written by :meth:`keep`; a ``state`` file there already
    is the site it starts as (``ValueError`` for another design's)."""

    def __init__(
        self,
        design_json: Any,
        rsi_address: tuple[str, int],
        target: StreamTarget,
        controller_config: ControllerConfig,
        time_scale: float = 1.0,
        seed: int = 0,
        report: Path | None = None,
        state: Path | None = None,
    ) -> None:
        self.design = parse_design(design_json)
        self.site = site_for_design(self.design)
        self.report_path, self.state_path = report, state
        self.clock = SimClock(time_scale)
        q0 = KR_ARM.ik(START_T_BASE_TCP @ inv(KR_GRIPPER.T_flange_tcp))
        self.controller = SimulatedKukaController(
            KR_ARM,
            KR_GRIPPER.T_flange_tcp,
            q0,
            rsi_address,
            self.clock,
            controller_config,
            listener=self.site.world,
        )
        self.camera = StreamedCameraPoses(self.site, design_json, self.clock, seed, target, wire_clock=time.time)
        self.resumed = state is not None and state.exists()
        if self.resumed:
            try:
                restore_site(self, json.loads(state.read_text()))
            except ValueError:  # another design's site: its file stays as it is
                self.controller.close()
                self.camera.close()
                raise

    def start(self, gateway_wait_s: float = GATEWAY_WAIT_S) -> KukaSite:
        """The camera streaming (it has sent one frame and heard its result), then, once the robot's gateway
        answers on the deployment's broker (``INSITU_BROKER_URL``; at most ``gateway_wait_s``), the RSI session:
        the operator switches RSI on when its sensor runs, as a KR C4 stops RSI after 100 unanswered cycles."""
        self.camera.start()
        asyncio.run(_gateway_heard(self.camera.target.robot_id, gateway_wait_s))
        self.controller.start()
        return self

    def report(self) -> dict[str, Any]:
        """Every planned wall block's staged block, whether it is placed, and its errors against the design."""
        return {"simulated_s": self.clock.now_s(), "blocks": placement_errors(self.design, self.site)}

    def keep(self) -> None:
        """:meth:`report` into the report file and the site's state into the state file, those it has."""
        if self.report_path is not None:
            _write_whole(self.report_path, self.report())
        if self.state_path is not None:
            _write_whole(self.state_path, site_snapshot(self))

    def close(self) -> None:
        """Stop the controller and the camera; the files kept as the site stands then."""
        self.controller.close()
        self.camera.close()
        self.keep()
