"""The mission runner: drives one stored inspection mission leg by leg and goal by goal, as the achiever drives
assembly runs.

:class:`MissionDriver` loads the mission, its checklist's components and its model's building and plans it
once, as ``insitu sim inspect`` does (:func:`app.inspection.mission.region_legs`): one *leg* per region of
each storey the items lie on (a storey's two flats joined only by their stairs are two legs: the Scout takes
no stairs), each with its start and its goal points, stored as the mission's ``goal_plan``
(:func:`legs_plan`: the goals of all legs in visit order, and per leg its storey, region, start, first goal,
goal count and unreachable items; items no goal can see are ``unreachable`` at once). It visits the goals in
order with :func:`app.inspection.mission.visit_goal` on an :class:`~app.inspection.mission.InspectionSite`
made for each leg (``make_site``: the leg's storey, the Scout at the leg's start). After every goal its items'
statuses and report lines, the false detections and ``goals_done`` (counted over all legs) are stored in one
transaction before the next goal, so a runner that died is taken over (the lease: ``driver``,
``heartbeat_at``, as ``workers.achiever``'s) and goes on at the first goal not done, on its leg, from the
pose of the last goal done (or the leg's start). Pause and abort arrive through the API as a changed
``status``, read before every goal: a paused mission waits after the goal in flight, an aborted one stops.
Each item decided is told to dashboards as an ``item_status`` live event, each change of the mission as
``mission_progress`` with the leg it is on (``leg_started`` at each). At the end the report
(``MissionReport.to_json()``) is stored in ``reports`` and the mission is ``completed``.

Setting the Scout down at a leg's start (``placement``): a real Scout cannot be teleported, so with
``"operator"`` the runner stops before each leg after the first, ``awaiting_placement`` (its
``mission_progress`` event names the leg's storey, region and start, building frame, metres), until an
operator has carried the Scout there and resumed the mission (``POST /api/v1/missions/{id}/resume``, a
supervisor's); the first leg's start is where the Scout is set down before the mission. The simulated site
is set down directly (``"set_down"``, the default): ``make_site`` builds each leg's site with the Scout at its
start, as ``insitu sim inspect`` does, and the mission goes on without waiting.

:func:`run` is the worker of the embedded default: each mission runs on the simulated site of its model's
storeys (``sim.inspection_mission``: a seeded 30 % of components missing, three thermostats as distractors,
the simulated Scout through its gateway, the simulated detector, labelled as such), one mission at a time.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, timedelta
from pathlib import Path
from typing import Any, Literal

from pydantic import TypeAdapter
from sqlalchemy import and_, or_, select, update
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from app.bim.building import Building, Component
from app.bim.cache import load_building
from app.bim.goals import Goal
from app.bim.models import BimComponent, BimModel, ChecklistItem
from app.bim.service import building_dir
from app.core.context import ServiceContext
from app.core.models import utcnow
from app.inspection.findings import Finding
from app.inspection.mission import (
    GoalOutcome,
    InspectionSite,
    Leg,
    MissionPlanner,
    finding_reports,
    goal_of_json,
    item_reports,
    merged_findings,
    region_legs,
    visit_goal,
    worker_reports,
)
from app.inspection.missions import OVER, item_status_event, leg_of
from app.inspection.models import InspectionMission, ItemStatus, Report
from app.inspection.report import ItemReport, MissionReport, WorkerPpeReport
from app.inspection.service import mission_items, publish, publish_progress
from app.robots.models import Robot
from app.robots.scout.drive import Pose2D
from app.sites.models import Site
from workers.achiever import CLAIM_POLL_S, LeaseLostError, RunLease, obey_emergency_stop

log = logging.getLogger(__name__)

ITEM_REPORT = TypeAdapter(ItemReport)
WORKER_REPORT = TypeAdapter(WorkerPpeReport)
SiteFactory = Callable[[Building, str, Pose2D, int], InspectionSite]
"""Makes the site a mission's leg runs on: (building, storey, the Scout's start, the mission's id)."""
Placement = Literal["set_down", "operator"]
"""How the Scout gets to a leg's start: set down by ``make_site`` (simulated), or carried by an operator."""


def legs_plan(legs: Sequence[Leg]) -> dict[str, Any]:
    """A mission's goal plan as stored: each leg's goal points (``MissionPlanner.plan`` from its start), in
    one list (``goals``, ``unreachable``, ``travel_m``, ``paper_goals``: a ``GoalPlan.to_json()`` of the
    whole mission, which ``goals_done`` counts), and per leg (``legs``) its storey, region, start and item
    count (``Leg.to_json``), its first goal's index, its goal count and the GUIDs it cannot reach."""
    plan: dict[str, Any] = {"goals": [], "unreachable": [], "travel_m": 0.0, "paper_goals": [], "legs": []}
    for leg in legs:
        part = leg.planner.plan(leg.items, leg.start_xy).to_json()
        plan["legs"].append(
            {
                **leg.to_json(),
                "first_goal": len(plan["goals"]),
                "goals": len(part["goals"]),
                "unreachable": [u["guid"] for u in part["unreachable"]],
            }
        )
        plan["travel_m"] = round(plan["travel_m"] + part["travel_m"], 3)
        for key in ("goals", "unreachable", "paper_goals"):
            plan[key] += part[key]
    return plan


@dataclass(frozen=True)
class Stretch:
    """The goals a runner visits on one leg: ``goals[done:stop]`` of the mission's, on ``planner``'s storey,
    from ``start`` (the leg's start, or the last goal done's pose when resumed within the leg)."""

    planner: MissionPlanner
    goals: list[Goal]
    done: int
    stop: int
    start: Pose2D


def simulated_site(building: Building, storey: str, start: Pose2D, mission_id: int) -> InspectionSite:
    """The embedded default's site: the simulated storey seeded by the mission's id (see the module docstring;
    every leg on a storey finds the same site), the Scout set down at ``start``."""
    from sim.bim_world import bim_world, site_truth
    from sim.inspection_data import scout_camera
    from sim.inspection_mission import SimulatedDetector, SimulatedInspectionSite

    truth = site_truth(building, storey, missing_share=0.3, distractors=3, obstacles=0, seed=mission_id)
    world = bim_world(building, storey, truth)
    return SimulatedInspectionSite(world, start, scout_camera(1.0), SimulatedDetector(), seed=mission_id)


class MissionDriver:
    """Runs mission ``mission_id`` on the sites ``make_site`` builds, one a leg, the Scout got to each leg's
    start as ``placement`` says (see the module docstring); ``lease`` (a claimed mission) is beaten before
    every goal, and the driver stops at once when the mission has another driver."""

    def __init__(
        self,
        ctx: ServiceContext,
        mission_id: int,
        make_site: SiteFactory = simulated_site,
        lease: RunLease | None = None,
        poll_s: float = 0.2,
        placement: Placement = "set_down",
    ) -> None:
        self.ctx, self.mission_id, self.make_site, self.lease, self.poll_s = ctx, mission_id, make_site, lease, poll_s
        self.placement = placement
        self.sessionmaker: async_sessionmaker[AsyncSession] = ctx.sessionmaker
        self.tasks: frozenset[str] = frozenset()  # the checklist's tasks besides installation
        self.robot_id: int | None = None
        self.components: dict[str, Component] = {}  # the checklist's, by GUID
        self.rows: dict[str, ItemStatus] = {}  # the mission's item rows, by GUID

    async def _load(self) -> tuple[InspectionMission, Building]:
        async with self.sessionmaker() as session:
            mission = await session.get(InspectionMission, self.mission_id)
            if mission is None or mission.bim_model_id is None:
                raise LookupError(f"mission {self.mission_id} or its BIM model is gone")
            model = await session.get(BimModel, mission.bim_model_id)
            rows = await session.execute(
                select(ItemStatus, BimComponent, ChecklistItem.inspect_for)
                .join(ChecklistItem, ChecklistItem.id == ItemStatus.checklist_item_id)
                .join(BimComponent, BimComponent.id == ChecklistItem.component_id)
                .where(ItemStatus.mission_id == self.mission_id)
                .order_by(ChecklistItem.id)
            )
            found = rows.all()
            pairs = [(r[0], r[1]) for r in found]
            self.tasks = frozenset(t for r in found for t in (r[2] or [])) - {"installation"}
            self.robot_id = mission.robot_id
            session.expunge_all()
        building = await asyncio.to_thread(load_building, building_dir(Path(self.ctx.settings.data_dir), model.sha256))
        by_guid = {c.guid: c for c in building.components}
        self.components = {c.guid: by_guid[c.guid] for _, c in pairs}
        self.rows = {c.guid: s for s, c in pairs}
        return mission, building

    async def _status(self) -> str:
        async with self.sessionmaker() as session:
            return str(
                await session.scalar(select(InspectionMission.status).where(InspectionMission.id == self.mission_id))
            )

    async def _beat(self) -> None:
        if self.lease is None:
            return
        async with self.sessionmaker() as session:
            result = await session.execute(
                update(InspectionMission)
                .where(InspectionMission.id == self.mission_id, InspectionMission.driver == self.lease.driver)
                .values(heartbeat_at=utcnow())
                .execution_options(synchronize_session=False)
            )
            await session.commit()
        if not result.rowcount:
            raise LeaseLostError(f"mission {self.mission_id} is driven by another worker now")

    async def _tell(self, change: str) -> None:
        """Tell dashboards ``change`` of the mission as stored, with the leg it is on (:func:`publish_progress`)."""
        async with self.sessionmaker() as session:
            mission = await session.get(InspectionMission, self.mission_id)
            await publish_progress(self.ctx, session, mission, change)

    async def _wait_while(self, statuses: tuple[str, ...]) -> str:
        """The mission's status once it is none of ``statuses`` (beating the lease meanwhile)."""
        status = await self._status()
        while status in statuses:
            await self._beat()
            await asyncio.sleep(self.poll_s)
            status = await self._status()
        return status

    async def _store(self, lines: list[ItemReport], goals_done: int, plan: dict) -> dict:
        """One goal's item statuses and report lines, its false detections and the goals done: one commit;
        the plan as stored. Never over an abort or pause the API set meanwhile (the status is left as it is)."""
        items = [line for line in lines if line.guid in self.rows]
        false_lines = [ITEM_REPORT.dump_python(line, mode="json") for line in lines if line.guid not in self.rows]
        plan = {**plan, "false_detections": [*plan.get("false_detections", []), *false_lines]}
        async with self.sessionmaker() as session:
            for line in items:
                await session.execute(
                    update(ItemStatus)
                    .where(ItemStatus.id == self.rows[line.guid].id)
                    .values(status=line.status, evidence=ITEM_REPORT.dump_python(line, mode="json"))
                )
            await session.execute(
                update(InspectionMission)
                .where(InspectionMission.id == self.mission_id)
                .values(goals_done=goals_done, goal_plan=plan)
            )
            await session.commit()
        for line in items:
            body = ITEM_REPORT.dump_python(line, mode="json")
            await publish(
                self.ctx, item_status_event(self.mission_id, self.rows[line.guid].checklist_item_id, line.guid, body)
            )
        return plan

    async def drive(self) -> str:
        """Run the mission until it is over (waiting while it is paused or awaiting placement); its status."""
        mission, building = await self._load()
        if mission.status in OVER:
            return mission.status
        from sim.inspection_data import scout_camera  # the Scout's camera (examples/camera.json)

        camera = scout_camera(1.0)
        planners: dict[str, MissionPlanner] = {}
        plan = mission.goal_plan
        if plan is None:
            legs = await asyncio.to_thread(region_legs, building, list(self.components.values()), camera)
            planners = {leg.planner.storey: leg.planner for leg in legs}
            plan = await asyncio.to_thread(legs_plan, legs)
            lines = self._unreachable_lines([(u["guid"], u["reason"]) for u in plan["unreachable"]])
            plan = await self._store(lines, 0, plan)
            await self._tell("planned")
        async with self.sessionmaker() as session:
            await session.execute(
                update(InspectionMission)
                .where(InspectionMission.id == self.mission_id, InspectionMission.started_at.is_(None))
                .values(started_at=utcnow())
            )
            await session.commit()
        goals = [goal_of_json(g) for g in plan["goals"]]
        done = mission.goals_done
        await self._tell("started")
        on = leg_of(plan, done)
        if on is None:
            raise LookupError(f"mission {self.mission_id}'s goal plan has no legs (stored before legs): post it again")
        for index in range(on["index"], len(plan["legs"])):
            leg = plan["legs"][index]
            stop = leg["first_goal"] + leg["goals"]
            if done >= stop:
                continue  # a leg of no goal: its items were unreachable when planned
            if done == leg["first_goal"] and done > 0 and self.placement == "operator":
                status, plan = await self._placed_by_operator(index, plan)
                if status != "running":
                    return status
            storey = leg["storey"]
            if storey not in planners:
                planners[storey] = MissionPlanner.of(building, storey, camera)
            start = Pose2D(*leg["start_xy"], 0.0) if done == leg["first_goal"] else Pose2D(*goals[done - 1].pose)
            status, plan = await self._drive_leg(Stretch(planners[storey], goals, done, stop, start), building, plan)
            if status != "running":
                return status
            done = stop
        return await self._finish()

    async def _placed_by_operator(self, index: int, plan: dict) -> tuple[str, dict]:
        """Wait, ``awaiting_placement``, until an operator has set the Scout down at leg ``index``'s start and
        resumed the mission; the mission's status then (``running``: placed) and the plan as stored. The
        plan remembers the leg asked for (``placement_asked``), so a runner taking over does not ask again
        for a Scout already placed."""
        while plan.get("placement_asked") != index:
            status = await self._wait_while(("paused",))
            if status != "running":
                return status, plan
            asked = {**plan, "placement_asked": index}
            async with self.sessionmaker() as session:
                result = await session.execute(
                    update(InspectionMission)
                    .where(InspectionMission.id == self.mission_id, InspectionMission.status == "running")
                    .values(status="awaiting_placement", goal_plan=asked)
                    .execution_options(synchronize_session=False)
                )
                await session.commit()
            if result.rowcount:
                plan = asked
                await self._tell("awaiting_placement")
        return await self._wait_while(("paused", "awaiting_placement")), plan

    async def _drive_leg(self, stretch: Stretch, building: Building, plan: dict) -> tuple[str, dict]:
        """One leg's goals on a site made for it (the Scout at ``stretch.start``); the status it stopped at
        (``running``: the leg is done) and the plan as stored. A Scout that cannot be set down there (the
        site refuses with ValueError, as the simulated one does) leaves the leg's items ``unreachable``."""
        storey = stretch.planner.storey
        try:
            site = await asyncio.to_thread(self.make_site, building, storey, stretch.start, self.mission_id)
        except ValueError as exc:
            reason = f"the Scout could not be set down at the leg's start: {exc}"
            guids = [g for goal in stretch.goals[stretch.done : stretch.stop] for g in goal.items]
            lines = self._unreachable_lines([(g, reason) for g in guids])
            return "running", await self._store(lines, stretch.stop, plan)
        await self._tell("leg_started")
        gateway = getattr(site, "gateway", None)  # the simulated site's: it obeys the robot's emergency stop
        control = None
        if gateway is not None and self.robot_id is not None:
            control = await obey_emergency_stop(self.ctx, self.robot_id, gateway)
        try:
            return await self._visit(site, stretch, plan)
        finally:
            if control is not None:
                control.cancel()
                await asyncio.gather(control, return_exceptions=True)

    async def _visit(self, site: InspectionSite, stretch: Stretch, plan: dict) -> tuple[str, dict]:
        """Visit the stretch's goals, storing each; the status it stopped at (``running``: all done) and the
        plan as stored."""
        closer = stretch.planner.closer(lambda: _where(site, stretch.start))
        components = self.components
        recess = stretch.planner.recess_m(list(components.values()))
        neighbours = stretch.planner.on_storey(list(components.values()))
        for index in range(stretch.done, stretch.stop):
            await self._beat()
            status = await self._wait_while(("paused",))
            if status != "running":
                return status, plan
            goal = stretch.goals[index]
            outcome: GoalOutcome = await asyncio.to_thread(
                visit_goal,
                site,
                index,
                goal,
                [components[g] for g in goal.items],
                closer,
                recess_m=recess,
                tasks=self.tasks,
                neighbours=neighbours,
                occluders=stretch.planner.occluders,
            )
            observed = outcome.window.captured_at if outcome.window is not None else utcnow()
            lines = item_reports(outcome, [components[g] for g in goal.items], observed)
            plan = await self._store(lines, index + 1, _with_findings(plan, outcome))
            await self._tell("goal_done")
        return "running", plan

    def _unreachable_lines(self, reasons: list[tuple[str, str]]) -> list[ItemReport]:
        """The report lines of items no goal serves: (GUID, why) each."""
        from app.inspection.bim_filter import unreachable
        from app.inspection.report import item_report

        lines = []
        for guid, reason in reasons:
            (verdict,) = unreachable([self.components[guid]], reason)
            lines.append(item_report(self.components[guid], verdict, utcnow()))
        return lines

    async def _finish(self) -> str:
        """Store the report and complete the mission (unless the API ended it meanwhile)."""
        async with self.sessionmaker() as session:
            mission = await session.get(InspectionMission, self.mission_id)
            plan = mission.goal_plan or {}
            site = await session.get(Site, mission.site_id)
            model = await session.get(BimModel, mission.bim_model_id) if mission.bim_model_id else None
            robot = await session.get(Robot, mission.robot_id) if mission.robot_id else None
            rows = await mission_items(session, self.mission_id)
            ended = utcnow()
            report = MissionReport(
                mission_id=mission.id,
                mission_name=mission.name,
                site_id=mission.site_id,
                site_name=site.name if site is not None else "",
                model_id=mission.bim_model_id,
                model_name=None if model is None else model.filename,
                robot_id=mission.robot_id,
                robot_name=None if robot is None else robot.name,
                started_at=_aware(mission.started_at or ended),
                ended_at=_aware(ended),
                items=tuple(ITEM_REPORT.validate_python(row.evidence) for row, _ in rows),
                false_detections=tuple(ITEM_REPORT.validate_python(x) for x in plan.get("false_detections", [])),
                **finding_reports(_findings_of(plan)),
                workers=tuple(WORKER_REPORT.validate_python(w) for w in plan.get("workers", [])),
            )
            result = await session.execute(
                update(InspectionMission)
                .where(InspectionMission.id == self.mission_id, InspectionMission.status == "running")
                .values(status="completed", ended_at=ended)
            )
            if not result.rowcount:
                await session.rollback()
                return await self._status()
            session.add(Report(mission_id=self.mission_id, body=report.to_json()))
            await session.commit()
        await self._tell("completed")
        log.info("mission %s completed", self.mission_id)
        return "completed"


def _findings_of(plan: dict) -> dict[str, list[Finding]]:
    """The defects and materials found so far, as the plan stores them (per section, Finding fields)."""
    return {
        section: [Finding(**{**f, "position_building_m": tuple(f["position_building_m"])}) for f in found]
        for section, found in plan.get("findings", {}).items()
    }


def _with_findings(plan: dict, outcome: GoalOutcome) -> dict:
    """``plan`` with a goal's defects and materials merged into the mission's and its workers added: stored
    with the goal, so a resumed mission carries on with what it had found."""
    if outcome.found is None:
        return plan
    findings = merged_findings(_findings_of(plan), outcome)
    workers = worker_reports(outcome, len(plan.get("workers", [])) + 1)
    return {
        **plan,
        "findings": {s: [dataclasses.asdict(f) for f in found] for s, found in findings.items()},
        "workers": [*plan.get("workers", []), *(WORKER_REPORT.dump_python(w, mode="json") for w in workers)],
    }


def _aware(value: Any) -> Any:
    return value if value.tzinfo is not None else value.replace(tzinfo=UTC)


def _where(site: InspectionSite, fallback: Pose2D) -> list[float]:
    """Where the robot believes it stands (the simulated site's gateway), for planning a closer look."""
    gateway = getattr(site, "gateway", None)
    pose = gateway.pose if gateway is not None else fallback
    return [float(pose[0]), float(pose[1])]


async def claim_mission(sessionmaker: async_sessionmaker[AsyncSession], lease: RunLease) -> int | None:
    """The next mission to run, claimed for ``lease.driver``: one left ``running``, ``paused`` or
    ``awaiting_placement`` by a runner
    whose heartbeat went stale first, else the oldest ``pending`` one, which becomes ``running``. Only a
    mission with a checklist is a runner's (the API creates no other; a row without one only routes frames)."""
    stale = utcnow() - timedelta(seconds=lease.stale_after_s)
    runnable = InspectionMission.checklist_id.is_not(None)
    abandoned = and_(
        runnable,
        InspectionMission.status.in_(("running", "paused", "awaiting_placement")),
        or_(InspectionMission.heartbeat_at.is_(None), InspectionMission.heartbeat_at < stale),
    )
    pending = and_(runnable, InspectionMission.status == "pending")
    async with sessionmaker() as session:
        for claimable, becomes in ((abandoned, None), (pending, "running")):
            candidates = list(
                await session.scalars(select(InspectionMission.id).where(claimable).order_by(InspectionMission.id))
            )
            for mission_id in candidates[:10]:
                values: dict[str, Any] = {"driver": lease.driver, "heartbeat_at": utcnow()}
                if becomes is not None:
                    values["status"] = becomes
                claimed = await session.execute(
                    update(InspectionMission)
                    .where(InspectionMission.id == mission_id, claimable)
                    .values(**values)
                    .execution_options(synchronize_session=False)
                )
                await session.commit()
                if claimed.rowcount:
                    return mission_id
    return None


async def _fail(ctx: ServiceContext, mission_id: int, error: str) -> None:
    async with ctx.sessionmaker() as session:
        mission = await session.get(InspectionMission, mission_id)
        if mission is None:
            return
        mission.status, mission.error, mission.ended_at = "failed", error[:2000], utcnow()
        await session.commit()
        await publish_progress(ctx, session, mission, "failed")


async def run(ctx: ServiceContext, make_site: SiteFactory = simulated_site, placement: Placement = "set_down") -> None:
    """The mission runner of the embedded default (see the module docstring)."""
    lease = RunLease(RunLease.new_driver())
    while True:
        mission_id = await claim_mission(ctx.sessionmaker, lease)
        if mission_id is None:
            await asyncio.sleep(CLAIM_POLL_S)
            continue
        try:
            await MissionDriver(ctx, mission_id, make_site, lease, placement=placement).drive()
        except LeaseLostError:
            log.warning("mission %s was taken over by another runner; left to it", mission_id)
        except Exception as exc:  # one broken mission must not end the worker
            log.exception("mission %s failed", mission_id)
            await _fail(ctx, mission_id, f"mission runner: {exc}")
